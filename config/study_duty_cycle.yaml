# A design study under a duty cycle of two load cases (issue 13; paper sec. 3.3 "one or several
# trajectories"): the shipped 3-DOF arm spends 70 % of its operating time on the pick-and-place of
# config/robot.yaml and 30 % on a palletising move planned time-optimal under the motor torque limits.
# Every configuration runs both cases (runs/cNN/pick.mcap, runs/cNN/palletise.mcap); J_osc and every
# criterion is the maximum over the cases (the worst case rates the design), each case's own values
# are the results.csv columns `<column>@<case>`; the lifetime is the duty-cycle mix
#   1/L = max over the critical points p of  sum_i share_i D_i,p / t_i
# (flexrobot_fatigue/duty_cycle.py), the same number as
#   flexrobot fatigue --case runs/cNN/pick.mcap:0.7 --case runs/cNN/palletise.mcap:0.3
# The time-optimal case is planned once for the reference configuration and stored as
# trajectory_palletise.csv (--resume reuses it).  Values are SI.
study:
  name: duty-cycle
  description: >-
    Wall thicknesses t1, t2 of the two elastic links under 70 % pick-and-place and 30 % palletising.
  robot: null                     # the shipped config/robot.yaml (its own trajectory is replaced)
  parameters:
    - key: links.1.section.t
      label: t1
      unit: mm
      values: [0.001, 0.002, 0.003, 0.004]
    - key: links.2.section.t
      label: t2
      unit: mm
      values: [0.002, 0.003, 0.004]
  reference:
    links.1.section.t: 0.004
    links.2.section.t: 0.004
  load_cases:                     # shares: fractions of the operating time, > 0, summing to 1
    - name: pick                  # the robot file's pick-and-place (double-S, jerk-limited)
      share: 0.7
      trajectory:
        kind: double_s
        waypoints:
          - [0.0, 0.1, -0.8]
          - [1.5708, 0.5, -1.2]
        v_max: [2.0, 2.0, 3.0]
        a_max: [10.0, 10.0, 15.0]
        j_max: [100.0, 100.0, 150.0]
        dwell: 0.5
        cycles: 1
    - name: palletise             # down to the pallet beside the base and back, minimum time
      share: 0.3
      trajectory:
        kind: time_optimal
        waypoints:
          - [0.0, 0.1, -0.8]
          - [-1.2, 0.4, -1.0]
          - [-1.2, 0.7, -1.5]
        v_max: [2.0, 2.0, 3.0]
        a_max: [10.0, 10.0, 15.0]
        dwell: 0.3
        cycles: 1
  fatigue:
    required_life_h: 20000
