"""The layers: a base that imports no component, components on it, the app on top.

Every ``import`` of every module is read from the source (function-level imports too, since a
lazy import is still a dependency), so a lower layer that reaches up fails here, naming the
module and the line.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE_DIRS = {
    "cnmpc_fleet": ROOT / "cnmpc_fleet",
    "fleet_operator": ROOT / "operator" / "fleet_operator",
    "cnmpc_node": ROOT / "cnmpc_node",
    "udp_proxy": ROOT / "udp_proxy",
    "sim": ROOT / "sim",
    "mission_planner": ROOT / "mission_planner",
    "local_cluster": ROOT / "local_cluster",
    "fleet_app": ROOT / "fleet_app",
}
BASE, COMPONENT, APP = 0, 1, 2
LAYER_NAMES = {BASE: "base", COMPONENT: "component", APP: "app"}
LAYERS: dict[str, int] = {
    # base: the spec, the ROS transport, the contracts and what every command line shares
    "cnmpc_fleet": BASE,
    # components: each one part of the system, on the base only
    "fleet_operator": COMPONENT,
    "cnmpc_node": COMPONENT,
    "udp_proxy": COMPONENT,
    "sim": COMPONENT,
    "mission_planner": COMPONENT,
    "local_cluster": COMPONENT,
    # the app: the `fleet` command and what wires components together
    "fleet_app": APP,
}
"""One layer per top-level folder: the folder a module sits in says its layer."""
COMPONENT_USES = {
    ("sim", "udp_proxy"),  # the agent end of the tunnel speaks the proxy's wire codec
    ("fleet_operator", "local_cluster"),  # `fleet bench reconcile` runs on it
    ("cnmpc_node", "fleet_operator"),  # `fleet calibrate --limits` checks Eq. 1-2's limits
    ("cnmpc_node", "udp_proxy"),  # the command key loads with the link key's checks (wire.keys)
}
"""The only imports between components: each a decision, not an accident."""


def unit_of(module: str) -> str:
    """The longest prefix of ``module`` that :data:`LAYERS` names."""
    parts = module.split(".")
    for end in range(len(parts), 0, -1):
        candidate = ".".join(parts[:end])
        if candidate in LAYERS:
            return candidate
    raise KeyError(module)


def modules() -> list[tuple[str, Path]]:
    found = []
    for package, folder in PACKAGE_DIRS.items():
        for path in sorted(folder.rglob("*.py")):
            relative = path.relative_to(folder).with_suffix("")
            parts = [package, *relative.parts]
            if parts[-1] == "__init__":
                parts.pop()
            found.append((".".join(parts), path))
    return found


def project_imports(path: Path) -> list[tuple[str, int]]:
    """(imported module, line) of every import of a project package in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        else:
            continue
        found += [(name, node.lineno) for name in names if name.split(".")[0] in PACKAGE_DIRS]
    return found


def violations(entries: list[tuple[str, Path]]) -> list[str]:
    """What breaks the layering among ``entries`` (module name, source file)."""
    problems = []
    for module, path in entries:
        source = unit_of(module)
        for target_module, line in project_imports(path):
            target = unit_of(target_module)
            if target == source:
                continue
            where = f"{path.name}:{line} ({module}) imports {target_module}"
            if LAYERS[target] > LAYERS[source]:
                problems.append(
                    f"{where}: the {LAYER_NAMES[LAYERS[source]]} layer may not import the "
                    f"{LAYER_NAMES[LAYERS[target]]} layer"
                )
            elif (
                LAYERS[source] == LAYERS[target] == COMPONENT
                and (source, target) not in COMPONENT_USES
            ):
                problems.append(f"{where}: a component import not in COMPONENT_USES")
    return problems


def test_every_module_belongs_to_a_layer() -> None:
    for module, _ in modules():
        unit_of(module)


def test_no_layer_imports_a_higher_one() -> None:
    assert violations(modules()) == []


@pytest.mark.parametrize(
    ("module", "source", "complaint"),
    [
        ("cnmpc_fleet.spec.bad", "from fleet_app.cli.main import main", "base layer"),
        ("fleet_operator.bad", "def f():\n    import fleet_app.demo.run\n", "component layer"),
        ("cnmpc_node.bad", "from mission_planner.node import PlannerNode", "COMPONENT_USES"),
    ],
)
def test_the_check_catches_an_upward_or_sideways_import(
    module: str, source: str, complaint: str, tmp_path: Path
) -> None:
    path = tmp_path / "bad.py"
    path.write_text(source)
    (problem,) = violations([(module, path)])
    assert complaint in problem


def test_every_top_level_package_has_its_layer() -> None:
    """A new top-level package must say which layer it is, so the folders keep showing them."""
    packages = {
        init.parent
        for init in [*ROOT.glob("*/__init__.py"), *ROOT.glob("operator/*/__init__.py")]
        if init.parent.name != "tests"
    }
    assert packages == set(PACKAGE_DIRS.values())
