"""Example robots for tests and benchmarks: serial chains of n elastic subsystems.

A robot-file builder (the mapping robot.parse_robot reads), kept out of the physics core
(flexrobot_sim/dynamics imports no robot parsing).
"""

from __future__ import annotations

from .robot import parse_robot


def elastic_chain_spec(n_links: int, *, length_m: float = 0.15, shapes=(3, 3, 2), kind: str = "poly",
                       section: dict | None = None, material: str = "S355", rigid_base: bool = False,
                       move_rad: float = 0.3, dwell_s: float = 0.5, static_start: bool = False) -> dict:
    """Robot description (the mapping robot.parse_robot reads) of a serial chain of n_links
    subsystems, each a motor-gearbox unit carrying an elastic link; joint axes alternate between
    the vertical z (yaw) and the horizontal -y (pitch), so the chain bends out of every plane.
    rigid_base: an extra first joint about z without a link (like the default robot's base).
    Load case: all joints move by move_rad and back (double-S, PD control, gravity compensation).
    static_start: start from the static equilibrium (simulate.py's root finder) instead of the
    undeformed pose (off by default: that root finder stalls on these stiff short links)."""
    if n_links < 1:
        raise ValueError("n_links must be >= 1")
    sec = section or {"profile": "hollow_square", "a": 0.04, "t": 0.003}
    n_v, n_w, n_t = shapes
    joints = []
    if rigid_base:
        joints.append(dict(name="base", offset=[0.0, 0.0, 0.0], axis=[0.0, 0.0, 1.0],
                           gearbox=dict(ratio=100.0, stiffness=3.0e4, damping=15.0, rotor_inertia=1.2e-4,
                                        torque_max=2000.0),
                           housing=dict(mass=4.0, cog=[0.0, 0.0, 0.1], inertia=[0.02, 0.02, 0.01]),
                           control=dict(kp=4000.0, kd=150.0)))
    links = []
    for i in range(n_links):
        axis = [0.0, 0.0, 1.0] if i % 2 == 0 else [0.0, -1.0, 0.0]
        joints.append(dict(name=f"j{i + 1}", offset=[0.0, 0.0, 0.0 if i or not rigid_base else 0.2], axis=axis,
                           gearbox=dict(ratio=100.0, stiffness=3.0e4, damping=10.0, rotor_inertia=1.0e-4,
                                        torque_max=2000.0),
                           housing=dict(mass=0.3, cog=[0.01, 0.0, 0.0], inertia=[5e-4, 5e-4, 5e-4]),
                           control=dict(kp=5000.0, kd=200.0)))
        links.append(dict(joint=len(joints), length=length_m, offset=[0.02, 0.0, 0.0], material=material,
                          section=dict(sec), shape_functions=dict(kind=kind, v=n_v, w=n_w, theta=n_t)))
    nj = len(joints)
    start = [0.2 * (-1) ** i for i in range(nj)]
    return dict(
        name=f"elastic-chain-{n_links}", gravity=[0.0, 0.0, -9.81], joints=joints, links=links,
        payload=dict(mass=0.2, cog=[0.02, 0.0, 0.0], inertia=[1e-4, 1e-4, 1e-4]),
        end_effector=dict(offset=[0.03, 0.0, 0.0]), control=dict(gravity_compensation=True),
        trajectory=dict(waypoints=[start, [s + move_rad for s in start]], v_max=[1.0] * nj, a_max=[4.0] * nj,
                        j_max=[40.0] * nj, dwell=dwell_s, cycles=1),
        simulation=dict(structural_damping=0.01, static_start=static_start))


def elastic_chain(n_links: int, **kw):
    """The Robot of elastic_chain_spec(n_links, **kw)."""
    return parse_robot(elastic_chain_spec(n_links, **kw))
