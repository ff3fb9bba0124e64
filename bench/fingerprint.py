"""What the engine computes, as digests: to show that a change to the code changes no number.

    python -m bench.fingerprint --out bench/results/fingerprint-NAME.json [--compare OTHER.json]

QNTRPO and TRPO with the defaults and with the ``paper`` preset train on Hopper-v5 (seed 0) for 4
iterations each. Per line it records the SHA-256 of ``progress.csv`` without its wall-time columns and the
SHA-256 of the final policy and value parameters (every tensor's bytes, in order). Runs are exact on one
CPU model, so two fingerprints compare only when both were taken on the same machine (recorded);
``--compare`` prints whether every digest of the two files agrees and exits 1 if one does not.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import pandas as pd
import torch

LINES = (("qntrpo", None), ("trpo", None), ("qntrpo", "paper"), ("trpo", "paper"))
TASK, SEED, ITERATIONS = "Hopper-v5", 0, 4


def fingerprint(algo: str, preset: str | None) -> dict[str, str]:
    from qntrpo.algos import ALGORITHMS

    agent = ALGORITHMS[algo](TASK, seed=SEED, preset=preset, n_workers=1)
    rows: list[dict] = []
    agent.learn(ITERATIONS * agent.config.batch_size, callback=rows.append)
    agent.close()
    progress = pd.DataFrame(rows)
    progress = progress[[c for c in progress.columns if not c.startswith("time_")]]
    parameters = hashlib.sha256()
    for module in (agent.policy, agent.value):
        for tensor in module.state_dict().values():
            parameters.update(tensor.detach().contiguous().numpy().tobytes())
    return {
        "iterations": str(len(progress)),
        "progress_sha256": hashlib.sha256(progress.to_csv(index=False).encode()).hexdigest(),
        "parameters_sha256": parameters.hexdigest(),
    }


def main(argv: list[str] | None = None) -> int:
    from qntrpo.engine.agent import machine

    parser = argparse.ArgumentParser(prog="python -m bench.fingerprint", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="the JSON file to write")
    parser.add_argument("--compare", default=None, help="an earlier fingerprint to compare with")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    result = {
        "machine": machine(),
        "task": TASK,
        "seed": SEED,
        "lines": {f"{algo} {preset or 'default'}": fingerprint(algo, preset) for algo, preset in LINES},
    }
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    if args.compare is None:
        return 0
    other = json.loads(Path(args.compare).read_text())
    if other["machine"] != result["machine"]:
        print(f"the fingerprints were taken on different machines: {other['machine']} and {result['machine']}")
        return 1
    same = True
    for line, digests in result["lines"].items():
        agrees = other["lines"].get(line) == digests
        same &= agrees
        print(f"{line:16s} {'same' if agrees else 'DIFFERENT'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
