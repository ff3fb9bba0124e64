"""Sweeps of runs from a spec, their reports, archives and plots (``qntrpo sweep``, ``report``, ``pack``,
``unpack``, ``plot``)."""
