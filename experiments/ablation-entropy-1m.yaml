# Trains only at an older qntrpo, its options retired: entropy_coef (qntrpo at commit 2d34c5c trains qntrpo-ent0.01). This qntrpo reports and evaluates its runs.
# QNTRPO with an entropy bonus (entropy_coef, docs/design.md) against experiments/1m.yaml's QNTRPO on the
# tasks where the latter plateaus as its policy entropy collapses: every other setting as in experiments/1m.yaml.
# Reproduce: qntrpo sweep experiments/ablation-entropy-1m.yaml --out runs/ablation-entropy-1m --report docs/results/ablation-entropy-1m
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
algos:
  qntrpo-ent0.01: {algo: qntrpo, entropy_coef: 0.01}
preset: paper   # the library's defaults when these runs were made (the paper's, Fisher on a fifth)
seeds: [0]
total_steps: 1000000
batch_size: 5000
fisher_fraction: 0.2
fisher_precision: float32
final_kl_limit: 0.05
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
