"""What each command does, as library functions: plan, fly, score, export, tsp, rescore,
refly, simulate. Each command of :mod:`flyplan.cli` calls one of them once."""
