"""Experiments: the paper's comparison table from one TOML configuration (`fuzzc experiment`).

config.py   read and check the configuration (one-line errors naming the file and key)
plan.py     the runs: tasks x variants x seeds, each a `fuzzc train` run directory
cells.py    run one run directory to completion (resumable), in any worker process
backends.py the local process pool and Ray
stats.py    interquartile means, stratified bootstrap intervals, probability of improvement
results.py  read the run directories into per-cell figures
report.py   RESULTS.md, results.json and the plots
runner.py   the whole experiment: checks, sweep, runs, report
"""
