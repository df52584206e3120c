"""Fatigue materials: elastic constants, static strengths and the synthetic S-N data, from YAML.

The file (default config/materials.yaml) holds a top-level mapping `materials:` of
name -> {E, G, density, R_m, R_e, sigma_W, M_sigma, k, N_D, source}, SI units (Pa, kg/m3).
sigma_W is the fully reversed (R = -1) endurance amplitude of the unnotched material, M_sigma the
FKM mean-stress sensitivity, k the slope and N_D the knee cycle number of the synthetic
Woehler line (FKM guideline, 6th ed. 2012, ch. 2 and 4).
"""

import math
from dataclasses import asdict, dataclass
from pathlib import Path

from flexrobot_common.errors import UserError
from flexrobot_common.paths import config_file
from flexrobot_common.yaml_file import read_yaml

DEFAULT_MATERIAL = "S355"     # used when neither --material nor the MCAP names one

_NUMERIC_KEYS = ("E", "G", "density", "R_m", "R_e", "sigma_W", "M_sigma", "k", "N_D")
_KEYS = _NUMERIC_KEYS + ("source",)


@dataclass(frozen=True)
class Material:
    name: str
    E_pa: float
    G_pa: float
    density_kg_m3: float
    R_m_pa: float
    R_e_pa: float
    sigma_W_pa: float
    M_sigma: float
    k: float
    N_D: float
    source: str

    def to_dict(self) -> dict:
        """Plain dict of the dataclass fields (exact floats; used by the accumulator state)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "Material":
        try:
            return cls(**data)
        except TypeError as exc:
            raise UserError(f"bad material record: {exc}") from None


def fkm_mean_stress_sensitivity(R_m_pa: float, a_M: float, b_M: float) -> float:
    """Mean-stress sensitivity M_sigma = a_M * 1e-3 * R_m/MPa + b_M.

    FKM guideline "Analytical strength assessment", 6th ed. (2012), ch. 2.4 / 4.4 (component
    fatigue strength, mean stress factor).

    a_M = 0.35, b_M = -0.1 for steel; a_M = 1.0, b_M = -0.04 for wrought aluminium.
    """
    return a_M * 1e-3 * (R_m_pa / 1e6) + b_M


def default_materials_path() -> Path:
    return config_file("materials.yaml")


def _material_from_entry(name: str, entry, path) -> Material:
    where = f"{path}: material {name!r}"
    if not isinstance(entry, dict):
        raise UserError(f"{where} must be a mapping of {', '.join(_KEYS)}")
    missing = [k for k in _KEYS if k not in entry]
    if missing:
        raise UserError(f"{where} lacks key {missing[0]!r}")
    unknown = [k for k in entry if k not in _KEYS]
    if unknown:
        raise UserError(f"{where} has unknown key {unknown[0]!r} (expected {', '.join(_KEYS)})")
    values = {}
    for key in _NUMERIC_KEYS:
        v = entry[key]
        if isinstance(v, bool) or not isinstance(v, int | float):
            # YAML 1.1 reads 2.1e11 (no dot) as a string; accept numeric strings too
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise UserError(f"{where} key {key!r} is not a number: {entry[key]!r}") from None
        v = float(v)
        if not math.isfinite(v):
            raise UserError(f"{where} key {key!r} is not finite: {v!r}")
        values[key] = v
    for key in ("E", "G", "density", "R_m", "R_e", "sigma_W", "k", "N_D"):
        if values[key] <= 0:
            raise UserError(f"{where} key {key!r} must be > 0, got {values[key]!r}")
    if not 0.0 <= values["M_sigma"] < 1.0:
        raise UserError(f"{where} key 'M_sigma' must be in [0, 1), got {values['M_sigma']!r}")
    if not isinstance(entry["source"], str) or not entry["source"].strip():
        raise UserError(f"{where} key 'source' must be a non-empty string naming where the values come from")
    return Material(
        name=str(name), E_pa=values["E"], G_pa=values["G"], density_kg_m3=values["density"],
        R_m_pa=values["R_m"], R_e_pa=values["R_e"], sigma_W_pa=values["sigma_W"],
        M_sigma=values["M_sigma"], k=values["k"], N_D=values["N_D"], source=entry["source"].strip())


# parsed materials files by (path, mtime, size): a study reads the same file for every link of
# thousands of configurations; an edited file is read again
_PARSED: dict[tuple, dict[str, Material]] = {}


def load_materials(path: str | None = None) -> dict[str, Material]:
    """All materials of a materials file (default: the shipped config/materials.yaml)."""
    p = Path(path) if path is not None else default_materials_path()
    try:
        st = p.stat()
        key = (str(p.resolve()), st.st_mtime_ns, st.st_size)
    except OSError:
        key = None                     # read_yaml names the problem
    if key in _PARSED:
        return dict(_PARSED[key])
    materials = _parse_materials(p)
    if key is not None:
        _PARSED[key] = materials
    return dict(materials)


def _parse_materials(p: Path) -> dict[str, Material]:
    doc = read_yaml(p, "materials")
    if not isinstance(doc, dict) or not isinstance(doc.get("materials"), dict) or not doc["materials"]:
        raise UserError(f"materials file {str(p)!r} needs a top-level mapping 'materials:' of name -> keys")
    return {str(name): _material_from_entry(str(name), entry, p) for name, entry in doc["materials"].items()}


def get_material(name: str, path: str | None = None) -> Material:
    """The named material; UserError naming the known ones when it is not in the file."""
    materials = load_materials(path)
    if name not in materials:
        raise UserError(f"unknown material {name!r} (known: {', '.join(sorted(materials))})")
    return materials[name]
