"""One source per model: no feature branches on a model's or a formulation's name.

The rule this test enforces, walking every module of ``src/servovalve`` with :mod:`ast`:

* outside the formulation modules (``servovalve/formulations/``) and the registry
  (``servovalve/valves/registry.py``) no comparison or membership test involves

  - a registry constant named like a formulation or model (``PRESSURE``, ``FLOW``, ``HF``,
    ``SQ``),
  - the ``formulation`` attribute of anything (a model's formulation is asked for its hooks,
    never compared), or
  - a string literal that is a registered model name (as registered or lower-case) or a
    formulation name, compared with a name-like operand (a variable or attribute whose name
    contains ``model``, ``name``, ``form``, ``kind``, or is ``m``);

* and no dict literal there is keyed by formulation names or model names only (two or more; a
  table per model is a field of its registry entry or a hook of its formulation).

Each model's own law modules (``valves/simplified.py``, ``valves/c5q.py``, ``valves/hf.py``)
hold no such branch either: they switch on a law's numeric code, which the registry assigns.
The formulations' hooks are checked for completeness here too (the rules of
:func:`servovalve.formulations.register`).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import servovalve
from servovalve.formulations import FORMULATIONS, HOOKS, OPTIONAL_HOOKS
from servovalve.valves.registry import MODELS

SRC = Path(servovalve.__file__).parent
ALLOWED = ("formulations/", "valves/registry.py")
CONSTANTS = {"PRESSURE", "FLOW", "HF", "SQ"}
NAMES = ({m.name for m in MODELS.values()} | {m.name.lower() for m in MODELS.values()}
         | set(FORMULATIONS))


def _strings(node) -> set[str]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return {node.value}
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return set().union(*(_strings(e) for e in node.elts)) if node.elts else set()
    return set()


def _ident(node) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


def _name_like(node) -> bool:
    ident = _ident(node)
    if ident is None:
        return False
    low = ident.lower()
    return low == "m" or any(k in low for k in ("model", "name", "form", "kind"))


def violations(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, what) of every model- or formulation-name branch in ``tree``."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
            flat = [e for op in operands
                    for e in (op.elts if isinstance(op, ast.Tuple | ast.List | ast.Set) else [op])]
            for op in flat:
                if _ident(op) in CONSTANTS:
                    out.append((node.lineno, f"compares registry constant {_ident(op)}"))
                if isinstance(op, ast.Attribute) and op.attr == "formulation":
                    out.append((node.lineno, "compares a .formulation"))
            for op in operands:
                hit = _strings(op) & NAMES
                if hit and any(_name_like(o) for o in operands if o is not op):
                    out.append((node.lineno, f"compares a name with {sorted(hit)}"))
        elif isinstance(node, ast.Dict):
            keys = set().union(*(_strings(k) for k in node.keys if k is not None)) \
                if node.keys else set()
            if len(keys) < 2 or not keys <= NAMES:
                continue  # a table with other keys (rig test aliases, ...) is no model table
            if len(keys & set(FORMULATIONS)) >= 2:
                out.append((node.lineno, f"table keyed by formulations {sorted(keys)}"))
            elif len(keys & {m.name for m in MODELS.values()}) >= 2:
                out.append((node.lineno, f"table keyed by models {sorted(keys)}"))
    return out


def _modules():
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if not rel.startswith(ALLOWED):
            yield rel, path


def test_no_model_name_branch_outside_the_models():
    found = [f"{rel}:{line}: {what}" for rel, path in _modules()
             for line, what in violations(ast.parse(path.read_text(), rel))]
    assert not found, "model/formulation-name branches:\n" + "\n".join(found)


@pytest.mark.parametrize("source,n", [
    ('if model.formulation == "hf": pass', 2),  # the attribute and the literal
    ("if m.formulation in (PRESSURE, FLOW): pass", 3),
    ('lw = 1.8 if name == "HF" else 1.2', 1),
    ('x = {"pressure": (), "flow": ("p12",)}', 1),
    ('x = {"linear": "tab:blue", "C5q": "tab:green"}', 1),
    ('ok = key == "flow"', 0),  # a rig curve's key, not a model
    ('alias = {"flow": "no_load", "pressure": "pressure_gain", "bode": "frequency"}', 0),
    ('ok = model.code == 3', 0),  # a law's code, assigned by the registry
])
def test_the_walk_sees_a_branch(source, n):
    """The walk itself: each kind of branch is found (and a look-alike is not)."""
    assert len(violations(ast.parse(source))) == n


@pytest.mark.parametrize("name", sorted(FORMULATIONS))
def test_formulation_provides_every_hook(name):
    """Every hook of the protocol, or the feature that needs a missing optional one refused."""
    f = FORMULATIONS[name]
    mod = f.hooks
    missing = [h for h in HOOKS if not hasattr(mod, h)]
    assert not missing, f"formulation {name} lacks {missing}"
    for hook, feature in OPTIONAL_HOOKS.items():
        if feature is not None and not hasattr(mod, hook):
            assert f.refusal(feature) is not None, (name, hook)
    assert tuple(mod.STATES) == f.states and mod.KIND == f.kind
    for refused in mod.REFUSALS.values():
        assert "{model}" in refused  # a refusal names the model
