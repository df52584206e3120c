"""The package layers (README "Architecture"), checked on the source by AST, no import needed:
flexrobot_common <- flexrobot_fatigue <- flexrobot_sim, the physics core flexrobot_sim/dynamics/
free of ROS, MCAP, the command line, the review and the study, no module-level import cycles in
the project, and function-level imports only of the optional heavy dependencies."""

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("flexrobot_common", "flexrobot_fatigue", "flexrobot_sim")

# Optional heavy dependencies a module may import inside a function (each with a '# why' comment):
# the viewer, plotting, distributed study, optimiser, trajectory, bridge and URDF libraries, and
# ROS (rclpy and the message packages) where a plain CLI command imports the module.
HEAVY = {"rerun", "dask", "distributed", "matplotlib", "optuna", "sqlalchemy", "toppra", "foxglove", "yourdfpy", "trimesh",
         "rclpy", "rcl_interfaces", "std_msgs", "sensor_msgs", "trajectory_msgs", "diagnostic_msgs",
         "rosgraph_msgs", "builtin_interfaces", "launch", "launch_ros", "ament_index_python"}
ROS = {"rclpy", "rcl_interfaces", "std_msgs", "sensor_msgs", "trajectory_msgs", "diagnostic_msgs",
       "rosgraph_msgs", "builtin_interfaces", "launch", "launch_ros", "rosbag2_py"}
# What the physics core must not import (besides ROS): MCAP and the outer parts of flexrobot_sim.
CORE_FORBIDDEN = {"mcap", "mcap_ros2", "rerun"} | {
    f"flexrobot_sim.{m}" for m in ("nodes", "review", "study", "optimize", "bag", "streams", "launch")}
CORE_FORBIDDEN_PREFIX = ("flexrobot_sim.cli",)          # cli, cli_sim, cli_trajectory, ...

# Function-level imports in the files of the physics core and the kernel warm-up (rewritten in a
# separate step of issue 15): listed one by one, so a new one fails the test.
PENDING = {
    ("flexrobot_sim.dynamics.integrate", "scipy.integrate"),
    ("flexrobot_sim.dynamics.integrate", "flexrobot_sim.dynamics.control"),
    ("flexrobot_sim.dynamics.link", "scipy.linalg"),
    ("flexrobot_sim.dynamics.subsystem_dynamics", "flexrobot_sim.robot"),
} | {("flexrobot_sim.kernels", t) for t in (
    "flexrobot_sim.dynamics.subsystem_dynamics", "flexrobot_sim.robot", "flexrobot_sim.simulate",
    "flexrobot_sim.dynamics", "flexrobot_sim.dynamics.stress", "flexrobot_sim.dynamics.model",
    "flexrobot_sim.dynamics.kinematics", "flexrobot_sim.dynamics.integrate",
    "flexrobot_sim.dynamics.subsystem_dynamics", "flexrobot_fatigue", "flexrobot_fatigue.accumulator",
    "flexrobot_fatigue.haigh", "flexrobot_fatigue.rainflow", "flexrobot_fatigue.woehler",
    "flexrobot_fatigue.material", "flexrobot_fatigue.periodic", "importlib", "pkgutil",
    "numba.core.registry", "flexrobot_sim", "os", "subprocess", "argparse", "flexrobot_sim.kernels",
    "flexrobot_sim.example_robots", "flexrobot_sim.dynamics.solver_interface", "flexrobot_sim.dynamics.end_effector",
    "flexrobot_sim.dynamics.rigid_robot", "numba.core")}


class Import:
    __slots__ = ("module", "target", "function_level", "line", "why")

    def __init__(self, module, target, function_level, line, why):
        self.module, self.target, self.function_level, self.line, self.why = \
            module, target, function_level, line, why

    def __repr__(self):
        where = "function-level " if self.function_level else ""
        return f"{self.module}:{self.line} {where}import {self.target}"


def project_modules(root: Path = REPO) -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _targets(module: str, is_package: bool, node, modules) -> list[str]:
    """The modules an import statement loads: `from pkg import sub` names the submodule when
    there is one, else the package."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if node.level:
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[:len(base) - (node.level - 1)]
        prefix = ".".join(base + ([node.module] if node.module else []))
    else:
        prefix = node.module
    return list(dict.fromkeys(f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in modules else prefix
                              for a in node.names))


def _has_why(lines: list[str], i: int) -> bool:
    """'# why' on the import's line, or above it: on the lines of the imports grouped with it or
    on the line before that group."""
    while i >= 0:
        if "# why" in lines[i]:
            return True
        if not lines[i].lstrip().startswith(("import ", "from ")):
            return False
        i -= 1
    return False


def module_imports(module: str, path: Path, modules) -> list[Import]:
    text = path.read_text()
    lines = text.splitlines()
    tree = ast.parse(text, filename=str(path))
    out = []

    def walk(nodes, in_function):
        for node in nodes:
            if isinstance(node, ast.Import | ast.ImportFrom):
                why = _has_why(lines, node.lineno - 1)
                for target in _targets(module, path.name == "__init__.py", node, modules):
                    out.append(Import(module, target, in_function, node.lineno, why))
            inner = in_function or isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            walk([c for c in ast.iter_child_nodes(node) if isinstance(c, ast.stmt | ast.excepthandler)], inner)

    walk(tree.body, False)
    return out


def all_imports(root: Path = REPO) -> list[Import]:
    modules = project_modules(root)
    return [imp for m, p in modules.items() for imp in module_imports(m, p, modules)]


def _in(target: str, package: str) -> bool:
    return target == package or target.startswith(package + ".")


def layer_violations(imports) -> list[str]:
    bad = []
    for imp in imports:
        root = imp.target.split(".")[0]
        if _in(imp.module, "flexrobot_common") and root in ("flexrobot_fatigue", "flexrobot_sim"):
            bad.append(f"{imp}: the base layer imports neither fatigue nor sim")
        if _in(imp.module, "flexrobot_fatigue") and root == "flexrobot_sim":
            bad.append(f"{imp}: flexrobot_fatigue never imports flexrobot_sim")
        if _in(imp.module, "flexrobot_sim.dynamics") and (
                root in ROS or root in CORE_FORBIDDEN or any(_in(imp.target, f) for f in CORE_FORBIDDEN)
                or imp.target.startswith(CORE_FORBIDDEN_PREFIX)):
            bad.append(f"{imp}: the physics core imports nothing from ROS, MCAP, CLI, review or study")
    return bad


def import_cycles(imports, modules) -> list[list[str]]:
    """Strongly connected components (more than one module, or a module importing itself) of
    the module-level import graph within the project (Tarjan)."""
    graph = {m: set() for m in modules}
    for imp in imports:
        if not imp.function_level and imp.target in graph and imp.target != imp.module:
            graph[imp.module].add(imp.target)
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def heavy_loads(imports, modules) -> dict[str, set[str]]:
    """The HEAVY dependencies each project module loads when imported (module level, transitively)."""
    edges = {m: set() for m in modules}
    for imp in imports:
        if not imp.function_level:
            edges[imp.module].add(imp.target)
    loads = {m: {t.split(".")[0] for t in ts if t.split(".")[0] in HEAVY} for m, ts in edges.items()}
    changed = True
    while changed:
        changed = False
        for m, targets in edges.items():
            for t in targets:
                extra = loads.get(t, set()) - loads[m]
                if extra:
                    loads[m] |= extra
                    changed = True
    return loads


def function_level_violations(imports, modules) -> list[str]:
    """A function-level import must defer a heavy dependency its module does not load already
    (a HEAVY one, or a project module that loads one) and say why on its line or the one above;
    everything else belongs at the top of the module."""
    loads = heavy_loads(imports, modules)
    bad = []
    for imp in imports:
        if not imp.function_level or (imp.module, imp.target) in PENDING:
            continue
        root = imp.target.split(".")[0]
        deferred = ({root} if root in HEAVY else loads.get(imp.target, set())) - loads[imp.module]
        if not deferred:
            bad.append(f"{imp}: belongs at the top of the module (nothing heavy to defer)")
        elif not imp.why:
            bad.append(f"{imp}: a deferred import needs a one-line '# why' comment")
    return bad


@pytest.fixture(scope="module")
def tree():
    modules = project_modules()
    return modules, [imp for m, p in modules.items() for imp in module_imports(m, p, modules)]


def test_layers_point_one_way(tree):
    _, imports = tree
    assert layer_violations(imports) == []


def test_no_import_cycles(tree):
    modules, imports = tree
    assert import_cycles(imports, modules) == []


def test_function_level_imports_only_for_heavy_optional_dependencies(tree):
    modules, imports = tree
    assert function_level_violations(imports, modules) == []


def test_the_checks_catch_what_they_forbid(tmp_path):
    """A forbidden import, a cycle and a needless function-level import in a scratch tree are
    each reported (the checks cannot pass by seeing nothing)."""
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / "flexrobot_sim" / "dynamics").mkdir()
    (tmp_path / "flexrobot_sim" / "dynamics" / "__init__.py").write_text("")
    (tmp_path / "flexrobot_common" / "base.py").write_text("from flexrobot_fatigue import lifetime\n")
    (tmp_path / "flexrobot_fatigue" / "lifetime.py").write_text("import flexrobot_sim.simulate\n")
    (tmp_path / "flexrobot_sim" / "dynamics" / "model.py").write_text("import rclpy\nfrom flexrobot_sim import bag\n")
    (tmp_path / "flexrobot_sim" / "bag.py").write_text("from flexrobot_sim import streams\n")
    (tmp_path / "flexrobot_sim" / "streams.py").write_text(
        "from flexrobot_sim.bag import x\n\ndef f():\n    import json\n    import rerun\n\n"
        "def g():\n    import matplotlib  # why: plots only on request\n")
    modules = project_modules(tmp_path)
    imports = all_imports(tmp_path)
    layers = layer_violations(imports)
    assert any("flexrobot_common.base" in v for v in layers)
    assert any("flexrobot_fatigue.lifetime" in v for v in layers)
    assert sum("flexrobot_sim.dynamics.model" in v for v in layers) == 2          # rclpy and bag
    assert import_cycles(imports, modules) == [["flexrobot_sim.bag", "flexrobot_sim.streams"]]
    deferred = function_level_violations(imports, modules)
    assert len(deferred) == 2
    assert "import json: belongs at the top" in deferred[0]
    assert "import rerun: a deferred import needs" in deferred[1]
