# Default design study: the paper's section 5.1 (Algorithm 1, Figs. 3-5).
# Wall thicknesses t1 (first elastic link) and t2 (second elastic link) of the hollow square
# tubes (edge a = 35 mm) each in {1, ..., 6} mm: 36 configurations, numbered
# c = k1 + 6 k2 + 1 (first parameter fastest), so 1-7-13-19-25-31 share t1 (Fig. 3).
# Values are SI (m); `unit` only sets how figures and the report show them.
study:
  name: paper-section-5
  description: >-
    Wall thicknesses of the two elastic links of the 3-DOF articulated arm, reference
    configuration t1 = t2 = 4 mm (m_0, and the representative load case), all 36
    configurations evaluated as in the paper's Fig. 4.
  robot: null                     # null: the shipped config/robot.yaml (paths relative to this file)
  set: {}                         # overrides applied to every configuration (dotted key: value)
  parameters:
    - key: links.1.section.t
      label: t1
      unit: mm
      values: [0.001, 0.002, 0.003, 0.004, 0.005, 0.006]
    - key: links.2.section.t
      label: t2
      unit: mm
      values: [0.001, 0.002, 0.003, 0.004, 0.005, 0.006]
  reference:                      # the initial configuration: m_0 of J_m
    links.1.section.t: 0.004
    links.2.section.t: 0.004
  constraints: []                 # e.g. "links.2.section.t <= links.1.section.t" (paper: t2 > t1 makes no sense)
  simulate:
    cycles: null                  # task cycles per configuration (null: the robot file's trajectory.cycles)
    rate_hz: null                 # output rate (null: the robot file's simulation.rate_hz)
  fatigue:
    required_life_h: 20000        # final design: lightest Pareto candidate with at least this lifetime
    angles_deg: [0, 180, 1]       # cutting planes phi: start, stop (exclusive), step
    haigh: fkm
    miner: original
