"""The fatigue-analysis parameters of the fatigue node and the lifetime monitor (material,
cutting-plane angles, Haigh diagram, Miner rule, materials file), checked before any data
arrive, and the status levels their diagnostics report."""

import math

import numpy as np

from flexrobot_common.errors import UserError
from flexrobot_common.ros_params import double_array_param, param
from flexrobot_fatigue.accumulator import load_kernels as load_accumulator_kernels
from flexrobot_fatigue.cutting_plane import as_angles_deg
from flexrobot_fatigue.haigh import haigh_code
from flexrobot_fatigue.material import DEFAULT_MATERIAL, load_materials
from flexrobot_fatigue.nodes.stress_input import StressChecker
from flexrobot_fatigue.periodic import analyse_period
from flexrobot_fatigue.woehler import miner_code


def analysis_params(node) -> dict:
    """The fatigue-analysis parameters of the fatigue node and the lifetime monitor, as keyword
    arguments (material, angles_deg, haigh, miner, materials_path) of their cores."""
    material = param(node, "material", "", "material for every point ('' = from the run info)")
    angles = double_array_param(node, "angles_deg", "cutting-plane angles, deg ([] = the default set)")
    haigh = param(node, "haigh", "fkm", "Haigh diagram: fkm or goodman")
    miner = param(node, "miner", "original", "Miner rule: original, elementary or haibach")
    materials_path = param(node, "materials_file", "", "materials YAML ('' = the shipped config/materials.yaml)")
    return dict(material=material, angles_deg=angles, haigh=haigh, miner=miner, materials_path=materials_path or None)


def checked_analysis(material: str, angles_deg, haigh: str, miner: str, materials_path):
    """The analysis settings of analysis_params, checked before any data arrive (UserError naming
    a bad one): (cutting angles in degrees or None for the default set, the materials table)."""
    haigh_code(haigh)
    miner_code(miner)
    angles = None if angles_deg is None or len(angles_deg) == 0 else as_angles_deg(angles_deg)
    materials = load_materials(materials_path)
    if material and material not in materials:
        raise UserError(f"unknown material {material!r} (known: {', '.join(sorted(materials))})")
    return angles, materials


class AnalysisCore:
    """What the ROS-free cores of the fatigue node and the lifetime monitor share: the analysis
    settings (checked by checked_analysis) and the run state stress_input.StressInput reads and
    writes (ready, accs, run_id, point_materials, rejected); each core adds start_run and
    feed_message and counts runs, messages and samples."""

    def __init__(self, *, material: str, angles_deg, haigh: str, miner: str, materials_path: str | None,
                 adopt_points: bool = True):
        self.material = material
        self.angles_deg, self.materials = checked_analysis(material, angles_deg, haigh, miner, materials_path)
        self.haigh, self.miner = haigh, miner
        self.point_materials: dict[str, str] | None = None
        self.checker = StressChecker(adopt_points=adopt_points)
        self.accs: dict = {}
        self.run_id: str | None = None                # the current run's id (None: no run info yet)
        self.run_start_ns: int | None = None
        self.runs = 0
        self.messages = 0
        self.samples = 0
        self.rejected = 0

    @property
    def ready(self) -> bool:
        """A run described (run info) or given up waiting for one (point_materials set): stresses
        wait for their run's description even with the material parameter, so a run's first
        messages cannot land in the previous run, and a restarted monitor holds its first messages
        until the run info tells whether they start a new run."""
        return self.point_materials is not None


def load_kernels(materials: dict) -> None:
    """The analysing nodes' start-up: the accumulator kernels and those of the fatigue node's
    estimate at each task-cycle end (periodic.analyse_period) ready before the first message."""
    material = materials.get(DEFAULT_MATERIAL) or next(iter(materials.values()))
    load_accumulator_kernels(material)
    analyse_period(np.array([0.0, 1.0, 0.0]), np.zeros(3), material, t_cycle_s=1.0, angles_deg=[0.0])


def finite_or_inf(x: float) -> float:
    return float(x) if math.isfinite(x) else math.inf


def level_for(consumed: float, warn: float, error: float) -> int:
    """diagnostic_msgs/DiagnosticStatus level (0 OK, 1 WARN, 2 ERROR) from a consumed fraction."""
    if not math.isfinite(consumed) or consumed >= error:
        return 2
    return 1 if consumed >= warn else 0
