"""Benchmarks of qntrpo (``python -m bench``); see bench/__main__.py."""
