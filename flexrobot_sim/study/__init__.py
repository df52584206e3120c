"""Design study (paper Algorithm 1 and section 5): parameter grid -> load-case simulations ->
Pareto front of (J_m, J_osc) -> fatigue of the candidates (Algorithm 2) -> final design.

Entry points: `flexrobot study` (cli.py) and run_study(load_study(path), out_dir) (runner.py).
"""
