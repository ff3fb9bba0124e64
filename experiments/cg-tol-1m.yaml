# Trains only at an older qntrpo, its options retired: cg_tol (qntrpo at commit 2d34c5c trains qntrpo-cgtol-3e-2). This qntrpo reports and evaluates its runs (docs/results/cg-tol-1m/runs.tar.gz).
# The learning check of a cheaper inner solve: QNTRPO's defaults with the inner CG solves stopped at a
# relative residual of 3e-2 (cg_tol; the default 1e-10 runs every solve to its 25-iteration budget) beside
# the defaults themselves, on the two development tasks the check asks for, 1M steps, seeds 0-2.
# bench.inner_solve (bench/results/inner-solve.md) re-solved the defaults' step on the same Hopper batches:
# at 3e-2 the step takes 32 CG iterations instead of 125 and 0.51 of the time, moves by 2.9% (3.9% at most),
# and its KL and surrogate gain are the same to four digits. A tolerance becomes a default only if it learns
# as the defaults do; the benchmark runs with the defaults frozen either way.
# The qntrpo cells are the benchmark's (experiments/benchmark.yaml, seeds 0-2 of its development tasks):
# a runs/cg-tol tree holds hard links of them, and only the 6 qntrpo-cgtol-3e-2 runs are new.
# Run: qntrpo sweep experiments/cg-tol-1m.yaml --out runs/cg-tol --workers 2
# Report: qntrpo report runs/cg-tol --spec experiments/cg-tol-1m.yaml --out docs/results/cg-tol-1m
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
algos:
  qntrpo: {}
  qntrpo-cgtol-3e-2: {algo: qntrpo, cg_tol: 0.03}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
