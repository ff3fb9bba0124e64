# The paper's experiment (its Figure 2 and Table 2): the four MuJoCo tasks (v5 here), 5 seeds,
# 500 iterations of batch 15000, γ 0.99, λ 0.97, δ̄ 0.1, K 10; the other QNTRM parameters are the paper's
# defaults. 4 envs × 2 algorithms × 5 seeds × 7.5M steps: a cluster job (--ray), not one for 2 cores.
# Reproduce: qntrpo sweep experiments/paper.yaml --out runs/paper --ray auto --report docs/results/paper
envs: [Humanoid-v5, HalfCheetah-v5, Hopper-v5, Walker2d-v5]
algos: [qntrpo, trpo]
seeds: 5
total_steps: 7500000
batch_size: 15000
gamma: 0.99
gae_lambda: 0.97
max_radius: 0.1
inner_iterations: 10
thresholds: {Humanoid-v5: 3000, HalfCheetah-v5: 1500, Hopper-v5: 2500, Walker2d-v5: 2500}
budgets: [1000000, 3000000, 7500000]
eval_episodes: 10
