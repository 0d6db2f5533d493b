"""The floors of DESIGN.md: a room imports only from its own floor's room or from floors below, at module
level and inside functions alike."""
import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "marvo"
#: physics, io, geometry (ground) < sim, pgo < matching < odometry < eval < cli and its commands
FLOORS = {"errors": 0, "weights": 0, "physics": 0, "io": 0, "geometry": 0, "sim": 1, "pgo": 1, "matching": 2,
          "odometry": 3, "eval": 4, "cli": 5, "commands": 5, "__init__": 5}
GROUND_SHARED = {"errors", "weights"}  # what every ground room may use


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module


def violations() -> list[str]:
    found = []
    for path in sorted(SRC.rglob("*.py")):
        room = path.relative_to(SRC).parts[0].removesuffix(".py")
        for line, module in _imports(path):
            parts = module.split(".")
            if parts[0] != "marvo" or len(parts) < 2 or parts[1] == room:
                continue
            target = parts[1]
            up = FLOORS[target] > FLOORS[room]
            # the ground rooms stay independent of each other
            sideways = FLOORS[room] == FLOORS[target] == 0 and target not in GROUND_SHARED
            if up or sideways:
                found.append(f"{path.relative_to(SRC)}:{line} imports {module}")
    return found


def test_every_room_is_on_a_floor():
    rooms = {p.relative_to(SRC).parts[0].removesuffix(".py") for p in SRC.rglob("*.py")}
    assert rooms <= set(FLOORS), rooms - set(FLOORS)


def test_no_room_imports_from_a_floor_above_its_own():
    assert violations() == []


def test_the_scan_sees_an_upward_import(tmp_path, monkeypatch):
    """The check itself can fail: a function-level import of eval from odometry is caught."""
    room = tmp_path / "marvo" / "odometry"
    room.mkdir(parents=True)
    (room / "bad.py").write_text("def f():\n    from marvo.eval.report import run_report\n    return run_report\n")
    monkeypatch.setattr(__import__(__name__), "SRC", tmp_path / "marvo")
    assert violations() == ["odometry/bad.py:2 imports marvo.eval.report"]
