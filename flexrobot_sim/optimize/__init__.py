"""Design optimisation beyond the grid (issue 14): multi-objective search (optuna's TPE, or
NSGA-II) over continuous, stepped and categorical robot parameters, with the study's criteria,
load case, fatigue stage and chosen-design rule, and the fatigue lifetime as a constraint."""
