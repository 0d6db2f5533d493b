"""docs/apis.md stays true: every dotted ``marvo.`` name it gives resolves, and so does every call it shows
in a bullet about a module (``name(...)`` or ``Class.method(...)`` looked up in that module)."""
import builtins
import importlib
import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "apis.md"


def resolve(dotted: str):
    """The object a dotted name names (a module, or attributes down from the longest importable module)."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


def _bullets() -> list[str]:
    text = DOC.read_text(encoding="utf-8")
    bullets, current = [], None
    for line in text.splitlines():
        if line.startswith("- "):
            current = [line[2:]]
            bullets.append(current)
        elif current is not None and line.startswith("  "):
            current.append(line.strip())
        else:
            current = None
    return [" ".join(b) for b in bullets]


def problems(bullets: list[str]) -> list[str]:
    found = []
    for bullet in bullets:
        codes = re.findall(r"`([^`]+)`", bullet)
        scopes = []  # what the bullet names: its modules and classes, then their modules and room
        for code in codes:
            name = re.match(r"(marvo(?:\.\w+)+)", code)
            if not name:
                continue
            try:
                obj = resolve(name.group(1))
            except (ImportError, AttributeError):
                found.append(f"{name.group(1)} does not resolve")
                continue
            module = obj if hasattr(obj, "__file__") else importlib.import_module(obj.__module__)
            room = importlib.import_module(".".join(module.__name__.split(".")[:2]))
            scopes += [obj, module, room]
        if not scopes:
            continue
        for code in codes:
            call = re.match(r"([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)\(", code)
            if not call or code.startswith("marvo") or call.group(1).split(".")[0] in dir(builtins) + MATH_NOTATION:
                continue
            if not any(_has(scope, call.group(1)) for scope in scopes + _classes(scopes)):
                found.append(f"{call.group(1)} is not in {scopes[1].__name__}")
    return found


#: formula notation the docs use inside backticks (the physics' symbols), not code
MATH_NOTATION = ["exp", "beta_D", "log"]


def _has(scope, dotted: str) -> bool:
    obj = scope
    for part in dotted.split("."):
        if not hasattr(obj, part):
            if hasattr(obj, "__path__"):  # a package: its submodule
                try:
                    obj = importlib.import_module(f"{obj.__name__}.{part}")
                    continue
                except ImportError:
                    return False
            return False
        obj = getattr(obj, part)
    return True


def _classes(scopes) -> list:
    """The classes the bullet's modules define (a method shown as ``step(...)`` belongs to one of them)."""
    return [v for s in scopes if hasattr(s, "__file__") for v in vars(s).values()
            if isinstance(v, type) and v.__module__ == s.__name__]


def test_every_name_and_call_in_docs_apis_exists():
    assert problems(_bullets()) == []


def test_the_check_catches_a_name_that_is_gone():
    assert problems(["`marvo.odometry.pipeline.run_sequence`: also `vanished_helper(x)`"]) == \
        ["vanished_helper is not in marvo.odometry.pipeline"]
    assert problems(["`marvo.io.units.no_such_thing`"]) == ["marvo.io.units.no_such_thing does not resolve"]
