# The documentation site: `make docs` builds it into site/ with every warning an error (CI runs it).
site_name: qntrpo
site_description: Quasi-Newton Trust Region Policy Optimization (QNTRPO) and TRPO for Gymnasium and Stable-Baselines3
docs_dir: docs
site_dir: site
strict: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Usage: usage.md
  - Reliability: reliability.md
  - API reference: api.md
  - Results:
      - Every study: results/index.md
      - Findings, study by study: results/findings.md
      - "The benchmark: the MuJoCo v5 suite": results/benchmark/report.md
      - "The benchmark: a reading": results/benchmark/reading.md
      - "Images: MinAtar": results/minatar/report.md
      - "Images: MinAtar, a reading": results/minatar/reading.md
      - "Headline: QNTRPO against both TRPOs": results/headline/report.md
      - "Headline: a reading": results/headline/reading.md
      - "The step screen: guards that free the step": results/step-screen/report.md
      - "The step screen: a reading": results/step-screen/reading.md
      - The quantile guard at 1M: results/step-confirm-1m/report.md
      - "The quantile guard at 1M: a reading": results/step-confirm-1m/reading.md
      - "Curvature: why the quasi-Newton step does no work": results/curvature/reading.md
      - "The curvature screen: a model that may curve down": results/curvature-screen/report.md
      - "The curvature screen: a reading": results/curvature-screen/reading.md
      - "The step-candidate screen: TRPO's step beside QNTRM's": results/step-candidate-screen/report.md
      - "The step-candidate screen: a reading": results/step-candidate-screen/reading.md
      - "The start line at 1M": results/start-confirm-1m/report.md
      - "The start line at 1M: a reading": results/start-confirm-1m/reading.md
      - TRPO at the same KL: results/matched-kl-1m/report.md
      - Parity with sb3-contrib's TRPO: results/parity/report.md
      - Parity, joint KL control: results/parity-jointkl/report.md
      - In Stable-Baselines3's own code: results/sb3/report.md
      - "The SB3 class at the defaults": results/sb3-defaults/report.md
      - "The SB3 class at the defaults: a reading": results/sb3-defaults/reading.md
      - "The SB3 class with the engine's normaliser timing": results/sb3-rollout-norm/report.md
      - "The SB3 class with the engine's normaliser timing: a reading": results/sb3-rollout-norm/reading.md
      - The fair test, first screen: results/fair-screen/report.md
      - "The fair test, second screen: the guards": results/guard-screen/report.md
      - The guard stop at 1M: results/guard-stop-1m/report.md
      - The entropy bound at 1M: results/entropy-bound-1m/report.md
      - The log-std by TRPO's step at 1M: results/log-std-trpo-1m/report.md
      - The ratio guard at 1M: results/ratio-guard-1m/report.md
      - Ratio-limit screen at 1M: results/ratio-screen-1m/report.md
      - A BFGS model that learns, at 1M: results/bfgs-1m/report.md
      - Sensitivity screen at 300k: results/sensitivity-screen/report.md
      - Sensitivity at 1M, 5 seeds: results/sensitivity-1m/report.md
      - "The paper's experiment at its own length": results/paper/report.md
      - "The paper's experiment: a reading": results/paper/reading.md
      - "The paper's Humanoid-v5 run with the defaults": results/paper-defaults/report.md
      - The paper's experiment at 1M steps: results/1m/report.md
      - Final KL check ablation: results/ablation-kl/report.md
      - Final KL check ablation at 1M: results/ablation-kl-1m/report.md
      - Surrogate clipping ablation at 1M: results/ablation-clip-1m/report.md
      - Entropy bonus ablation at 1M: results/ablation-entropy-1m/report.md
      - Batch-size ablation at 1M: results/ablation-batch-1m/report.md
      - Small tasks: results/small/report.md
      - Speed settings: results/speedups/report.md
      - Value network in float32 at 1M: results/value-precision-1m/report.md
      - EnvPool against Gymnasium at 1M: results/envpool-1m/report.md
      - "A residual stop for the inner CG at 1M": results/cg-tol-1m/report.md
      - "A residual stop for the inner CG: a reading": results/cg-tol-1m/reading.md
      - Step ratios: results/ratios/ratios.md
      - Step ratios on the zoo engine: results/ratios-zoo/ratios.md
      - Step ratios late in a run: results/ratios-zoo-late/ratios.md
      - Step ratios of the BFGS models: results/ratios-bfgs/ratios.md
      - Narrowing by accepted inner steps: results/narrowing/narrowing.md
  - Design: design.md
  - Performance: performance.md
  - Contributing: contributing.md
validation:
  nav:
    omitted_files: warn
  links:
    not_found: warn
    anchors: warn
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
