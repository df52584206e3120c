# Default robot: the paper's 3-DOF articulated arm with two elastic links (Fig. 3), tuned so that the
# design study over the wall thicknesses t1, t2 in {1..6} mm shows the paper's Figs. 4 and 5:
# aluminium tubes (a = 35 mm, 0.9 m + 0.8 m) carrying a 2 kg payload on compliant harmonic-drive-
# like gears (c = 1.5e4 / 1.0e4 / 5e3 N m/rad) under plain motor-side PD control.  Thin first links
# oscillate (link compliance), thick links load the gears and the PD loop (gear compliance, tracking
# lag), so J_osc has an interior minimum along t1 = t2; the lightest design exceeds the fatigue
# limit of EN AW-6082 T6 at the first link's root, the next ones do not.
# SI units (m, kg, s, N, rad).  Dotted-key overrides use 1-based list entries: links.1 is the first
# elastic link (t1), links.2 the second (t2), joints.1 the base joint (flexrobot_sim/robot.py).
#
# Joint frames: at q = 0 all frames are aligned with the world (x forward, z up); a joint sits at
# `offset` in the tip frame of the body before it.  Shoulder and elbow turn about -y, so positive
# angles lift the arm.  Gearbox values are referred to the output side (rotor_inertia J_M on the
# motor shaft, seen as J_M i_G^2).  Housings turn with their joint (mass, COG, inertia about the COG).
name: flexrobot-3dof
materials_file: null            # null: the shipped config/materials.yaml
gravity: [0.0, 0.0, -9.81]
joints:
  - name: base                  # about the vertical axis
    offset: [0.0, 0.0, 0.0]
    axis: [0.0, 0.0, 1.0]
    gearbox: {ratio: 120.0, stiffness: 1.5e+4, damping: 20.0, rotor_inertia: 0.6e-4, torque_max: 400.0}
    housing: {mass: 12.0, cog: [0.0, 0.0, 0.25], inertia: [0.15, 0.15, 0.08]}
    control: {kp: 8000.0, kd: 450.0}
    limits: {q_min: -3.1416, q_max: 3.1416, v_max: 3.0}
  - name: shoulder              # horizontal axis; positive lifts the arm
    offset: [0.0, 0.0, 0.45]
    axis: [0.0, -1.0, 0.0]
    gearbox: {ratio: 120.0, stiffness: 1.0e+4, damping: 12.0, rotor_inertia: 0.6e-4, torque_max: 400.0}
    housing: {mass: 6.0, cog: [0.0, 0.0, 0.0], inertia: [0.03, 0.03, 0.03]}
    control: {kp: 8000.0, kd: 400.0}
    limits: {q_min: -1.6, q_max: 1.6, v_max: 3.0}
  - name: elbow                 # horizontal axis at the deformed tip of link 1
    offset: [0.0, 0.0, 0.0]
    axis: [0.0, -1.0, 0.0]
    gearbox: {ratio: 100.0, stiffness: 5.0e+3, damping: 5.0, rotor_inertia: 0.3e-4, torque_max: 150.0}
    housing: {mass: 2.0, cog: [0.0, 0.0, 0.0], inertia: [0.007, 0.007, 0.007]}
    control: {kp: 3000.0, kd: 150.0}
    limits: {q_min: -2.6, q_max: 2.6, v_max: 4.0}
links:
  - joint: shoulder             # link1 (t1)
    length: 0.9
    offset: [0.0, 0.0, 0.0]
    material: EN AW-6082 T6
    section: {profile: hollow_square, a: 0.035, t: 0.004}
  - joint: elbow                # link2 (t2)
    length: 0.8
    offset: [0.0, 0.0, 0.0]
    material: EN AW-6082 T6
    section: {profile: hollow_square, a: 0.035, t: 0.004}
payload: {mass: 2.0, cog: [0.05, 0.0, 0.0], inertia: [0.002, 0.002, 0.002]}
end_effector: {offset: [0.05, 0.0, 0.0]}
control: {gravity_compensation: true}
trajectory:                     # pick -> place -> back, rest to rest, jerk-limited (trajectory.py)
  waypoints:
    - [0.0, 0.1, -0.8]
    - [1.5708, 0.5, -1.2]
  v_max: [2.0, 2.0, 3.0]
  a_max: [10.0, 10.0, 15.0]
  j_max: [100.0, 100.0, 150.0]
  dwell: 0.5
  cycles: 1
simulation:
  rate_hz: 1000.0
  substeps: 1
  shape_functions: {kind: poly, v: 3, w: 3, theta: 2}
  quadrature_points: null       # null: max(n) + 3 Gauss stations per link
  geometric_stiffening: true
  structural_damping: 0.01      # damping ratio at each link's first clamped bending mode (D = beta K_el)
  rotary_inertia: false         # Euler-Bernoulli: no bending rotary inertia of the slices
  rho_inf: 0.8                  # generalized-alpha high-frequency dissipation
  newton_tol: 1.0e-8 
  max_newton: 12
  static_start: true            # start from the static equilibrium at q_d(0)
  dynamics: auto                # auto: the faster for this robot (recursive from 2 elastic links) | direct | recursive
