"""Experiments on MineSAR: everything that runs the system to measure it, never part of it.

Run each from the repository root as ``python -m experiments.NAME`` (``--help`` on each); the
default paths (``docs/results/``, ``configs/``, ``models/``, ``runs/``) are the checkout's.

- Table III: ``table3_protocol`` (the plan as data: methods, worlds and their complex
  counterparts, result file names), ``run_table3`` (the launcher: trains and evaluates the
  plan, resumable), ``table3`` (docs/results/table3/table3.md and the README block from the committed
  JSON), ``plot_table3`` (Figs. 4 and 5), ``plot_trajectories`` (Fig. 6), ``train_sac`` (SB3 SAC).
- Benchmarks: ``bench_env``, ``bench_learner``, ``bench_roofline``, ``bench_distributed``,
  ``bench_scaling``, ``bench_e2e``, ``bench_vs_sb3``, ``bench_deploy`` (``report_out``: their
  print-and-keep report tail).
- Curves: ``plot_curves``, ``compare_curves``. Robustness: ``dr_falloff``; the sim-to-firmware
  gap (ArduCopter SITL): ``ardupilot_gap``. Baseline: ``eval_scripted``. Soak: ``soak`` (``scripts/soak.sh``). The README's models table:
  ``models_table``.

Layering: ``experiments`` imports ``minesar``, ``learner``, ``actors`` and ``deploy``; none of
them imports ``experiments`` (tests/test_layering.py).
"""
