"""The layers of DESIGN §3, kept by reading every module's imports."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LEAVES = ["swarm/protocol.py", "swarm/scenario.py", "swarm/scenario_targets.py", "swarm/kinematics.py",
          "swarm/transport.py", "swarm/membership.py", "swarm/errors.py", "swarm/inbox.py", "swarm/roles.py",
          "swarm/visibility.py", "swarm/arrays.py"]
PURE = ["coordinator/weights.py", "coordinator/graph.py", "coordinator/config.py", "coordinator/objectives.py",
        "swarm/protocol.py", "swarm/scenario.py", "swarm/scenario_targets.py", "swarm/kinematics.py",
        "worldsim/motion.py", "worldsim/world.py", "swarm/visibility.py", "worldsim/viewer.py",
        "swarm/arrays.py"]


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
