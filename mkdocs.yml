# The documentation site: `make docs` builds it into site/ with every warning an error (CI runs it).
site_name: qntrpo
site_description: Quasi-Newton Trust Region Policy Optimization (QNTRPO) and TRPO for Gymnasium and Stable-Baselines3
docs_dir: docs
site_dir: site
strict: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - API reference: api.md
  - Design: design.md
  - Performance: performance.md
  - Results:
      - Parity with sb3-contrib's TRPO: results/parity/report.md
      - Parity, joint KL control: results/parity-jointkl/report.md
      - The fair test, first screen: results/fair-screen/report.md
      - "Headline: QNTRPO against both TRPOs": results/headline/report.md
      - "Headline: a reading": results/headline/reading.md
      - Sensitivity screen at 300k: results/sensitivity-screen/report.md
      - Sensitivity at 1M, 5 seeds: results/sensitivity-1m/report.md
      - "The paper's experiment at its own length": results/paper/report.md
      - "The paper's experiment: a reading": results/paper/reading.md
      - "The paper's Humanoid-v5 run with the defaults": results/paper-defaults/report.md
      - The paper's experiment at 1M steps: results/1m/report.md
      - Batch-size ablation at 1M: results/ablation-batch-1m/report.md
      - Final KL check ablation: results/ablation-kl/report.md
      - Final KL check ablation at 1M: results/ablation-kl-1m/report.md
      - Surrogate clipping ablation at 1M: results/ablation-clip-1m/report.md
      - Entropy bonus ablation at 1M: results/ablation-entropy-1m/report.md
      - Speed settings: results/speedups/report.md
      - Small tasks: results/small/report.md
      - Step ratios: results/ratios/ratios.md
      - Step ratios on the zoo engine: results/ratios-zoo/ratios.md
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
