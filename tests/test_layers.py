"""The layers of DESIGN §3, kept by reading every module's imports."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LEAVES = ["swarm/protocol.py", "swarm/bus.py", "swarm/scenario.py", "swarm/scenario_targets.py", "swarm/kinematics.py",
          "swarm/transport.py", "swarm/membership.py", "swarm/errors.py", "swarm/inbox.py",
          "swarm/visibility.py", "swarm/arrays.py"]
PURE = ["coordinator/weights.py", "coordinator/graph.py", "coordinator/config.py", "coordinator/objectives.py",
        "swarm/protocol.py", "swarm/scenario.py", "swarm/scenario_targets.py", "swarm/kinematics.py",
        "worldsim/motion.py", "worldsim/world.py", "swarm/bus.py", "swarm/visibility.py", "worldsim/viewer.py",
        "swarm/arrays.py", "coordinator/estimation.py"]
# zenoh only in the transport and the process entry points: the transport modules import it;
# the entry points (modules that are nothing but a process's edge, and functions named
# main/build_parser elsewhere) reach it through swarm.transport; every node and the
# in-process run take a swarm.bus.Bus and import neither.
TRANSPORT = {"swarm/transport.py", "swarm/membership.py"}
ENTRY_MODULES = {"swarm/agent_main.py", "swarm/run/roles.py", "swarm/run/launch.py"}
ENTRY_FUNCTIONS = {"main", "build_parser"}
ZENOH_SIDE = ("zenoh", "swarm.transport")


def zenoh_imports(path: Path) -> list[tuple[str, str | None]]:
    """(module imported, enclosing function or None) for every import of the zenoh side."""
    found = []

    def visit(node, func):
        for child in ast.iter_child_nodes(node):
            inner = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else func
            names = []
            if isinstance(child, ast.Import):
                names = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom) and child.module:
                names = [child.module] + [f"{child.module}.{a.name}" for a in child.names]
            found.extend((n, func) for n in names if any(n == z or n.startswith(z + ".") for z in ZENOH_SIDE))
            visit(child, inner)
    visit(ast.parse(path.read_text()), None)
    return found


def imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def modules():
    for pkg in ("swarm", "coordinator", "worldsim"):
        yield from sorted((ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("path", list(modules()), ids=lambda p: str(p.relative_to(ROOT)))
def test_nothing_outside_swarm_run_imports_it(path):
    if "swarm/run" in path.as_posix():
        return
    assert not any(n.startswith("swarm.run") for n in imports(path))


@pytest.mark.parametrize("rel", LEAVES)
def test_leaves_import_no_role_package(rel):
    assert not any(n.split(".")[0] in ("coordinator", "worldsim") for n in imports(ROOT / rel))


@pytest.mark.parametrize("rel", PURE)
def test_pure_modules_import_neither_zenoh_nor_cvxpy(rel):
    assert not any(n.split(".")[0] in ("zenoh", "cvxpy") for n in imports(ROOT / rel))


def test_agent_imports_no_solver():
    assert not any(n.split(".")[0] in ("cvxpy", "clarabel", "coordinator") for n in imports(ROOT / "swarm/agent.py"))


@pytest.mark.parametrize("path", list(modules()), ids=lambda p: str(p.relative_to(ROOT)))
def test_cvxpy_only_in_coordinator_formulation(path):
    if "coordinator/formulation/" in path.as_posix():
        return
    assert "cvxpy" not in {n.split(".")[0] for n in imports(path)}


@pytest.mark.parametrize("path", sorted((ROOT / "worldsim").rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT)))
def test_worldsim_imports_no_coordinator(path):
    assert "coordinator" not in {n.split(".")[0] for n in imports(path)}


@pytest.mark.parametrize("path", list(modules()), ids=lambda p: str(p.relative_to(ROOT)))
def test_zenoh_only_in_the_transport_and_the_process_entry_points(path):
    rel = path.relative_to(ROOT).as_posix()
    if rel in TRANSPORT:
        return
    for name, func in zenoh_imports(path):
        assert name.split(".")[0] != "zenoh", f"{rel} imports {name}: zenoh belongs in swarm/transport.py"
        assert rel in ENTRY_MODULES or func in ENTRY_FUNCTIONS, \
            f"{rel} imports {name} outside a process entry point (function {func})"


def test_the_in_process_run_loads_no_zenoh():
    code = ("import sys; from swarm.run.sim import run_sim; from swarm.scenario import load_scenario; "
            "run_sim(load_scenario('fig7').with_overrides(steps=2), progress=False); "
            "bad = [m for m in sys.modules if m.split('.')[0] == 'zenoh' or m == 'swarm.transport']; "
            "sys.exit(str(bad) if bad else 0)")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
