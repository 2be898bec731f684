"""Tuning: study files and the optimisation of a gait against the foot moments.

docs/method.md section 8: study files (:mod:`.study`) and CMA-ES (or another Optuna
sampler) over the detailed model, with resumable storage and a report (:mod:`.optimize`).
"""
