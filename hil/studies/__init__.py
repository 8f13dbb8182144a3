"""Work that runs in one process without a bus: the closed loop and its batched twin, ``simulate``, the paper suite,
the accuracy study and report, analysis plots. Uses only ``hil.core``; nothing else imports it
but the CLI.
"""

__all__ = ["accuracy", "accuracy_capture", "accuracy_capture_report", "accuracy_compare", "accuracy_report", "adaptation",
           "accuracy_sweep", "analysis_plots", "batched", "batched_metrics", "closed_loop", "fixed_point",
           "friction_study", "goal", "libm_tanh", "paper", "paper_cases", "paper_report", "simulate", "sweep",
           "sweep_grid", "sweep_report", "tune"]
