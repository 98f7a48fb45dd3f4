"""Print the conformance matrix (every registered model × every feature) as a Markdown table.

Runs the cells of ``tests/test_conformance.py`` in this process, one after another, and reports
each as ``pass``, ``refuses`` (the reason the model's formulation declares, which the feature
raised) or ``FAIL`` (the first line of what went wrong), with footnotes and the time per cell.

    python benchmarks/conformance.py                    # every cell
    python benchmarks/conformance.py --fast             # without the cells marked slow
    python benchmarks/conformance.py --toy              # also the toy model of test_toy_model
    python benchmarks/conformance.py --models C5,HF --markdown matrix.md
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def run_matrix(models: list[str], fast: bool, component: str | None = None
               ) -> tuple[dict, dict]:
    """(outcome, seconds) per (model, feature); outcome ``(kind, text)``. With ``component`` (a
    name of ``test_conformance.COMPONENTS``) the component's row: its features, the component on.
    """
    import pytest
    from test_conformance import (
        CELLS,
        COMPONENT_FEATURES,
        QUICK_COMPONENT_FEATURES,
        check_cell,
        check_component_cell,
    )

    out, secs = {}, {}
    for model in models:
        for feature, cell in CELLS.items():
            if component is not None and feature not in COMPONENT_FEATURES:
                out[model, feature] = ("n/a", "takes no scenario from the matrix")
                continue
            slow = cell.slow(model) or (component is not None
                                        and feature not in QUICK_COMPONENT_FEATURES.get(
                                            component, ()))
            if fast and slow:
                out[model, feature] = ("not run", "slow")
                continue
            t0 = time.perf_counter()
            with tempfile.TemporaryDirectory(prefix="conformance_") as tmp:
                try:
                    text = (check_cell(model, feature, Path(tmp)) if component is None else
                            check_component_cell(component, model, feature, Path(tmp)))
                    kind, _, note = text.partition(": ")
                    out[model, feature] = (kind, note)
                except pytest.skip.Exception as e:
                    out[model, feature] = ("skipped", str(e))
                except BaseException as e:  # noqa: BLE001 - a failed cell, reported
                    if isinstance(e, KeyboardInterrupt):
                        raise
                    first = (str(e).strip().splitlines() or [""])[0]
                    if not first:  # a bare assert: where it failed
                        fr = traceback.extract_tb(e.__traceback__)[-1]
                        first = f"{Path(fr.filename).name}:{fr.lineno}: {fr.line}"
                    out[model, feature] = ("FAIL", f"{type(e).__name__}: {first}"[:300])
            secs[model, feature] = time.perf_counter() - t0
            print(f"{model:>8} {feature:<15} {out[model, feature][0]:<8} "
                  f"{secs[model, feature]:7.2f} s", file=sys.stderr, flush=True)
    return out, secs


def markdown(models: list[str], features: list[str], out: dict, secs: dict) -> str:
    """The matrix as a Markdown table with footnotes for refusals and failures."""
    notes: list[str] = []
    head = "| model | " + " | ".join(features) + " |\n|---|" + "---|" * len(features) + "\n"
    rows = []
    for m in models:
        cells = []
        for f in features:
            kind, text = out[m, f]
            if kind in ("refuses", "FAIL", "skipped") or "refused" in text:
                notes.append(f"{len(notes) + 1}. {m} × {f}: {text}")
                part = " (part)" if kind == "pass" else ""
                label = "**FAIL**" if kind == "FAIL" else kind + part
                cells.append(f"{label} [{len(notes)}]")
            else:
                cells.append(kind)
        rows.append(f"| {m} | " + " | ".join(cells) + " |")
    n = {k: sum(1 for v in out.values() if v[0] == k) for k in ("pass", "refuses", "FAIL")}
    run = sum(secs.values())
    tail = (f"\n{len(out)} cells: {n['pass']} pass, {n['refuses']} refuse by name, "
            f"{n['FAIL']} fail; {run:.0f} s in all.\n")
    return head + "\n".join(rows) + "\n" + tail + ("\n" + "\n".join(notes) + "\n" if notes else "")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fast", action="store_true", help="leave out the cells marked slow")
    ap.add_argument("--toy", action="store_true",
                    help="register the toy model of tests/test_toy_model.py and add its row")
    ap.add_argument("--models", help="comma-separated model names (default: the registry)")
    ap.add_argument("--markdown", type=Path, help="also write the table to this file")
    ap.add_argument("--component", help="run a system component's row instead: oil (the "
                                        "paper's scenario on a named fluid at 0 degC), coil "
                                        "(the coil on at 80 degC) or line (2 m lines)")
    a = ap.parse_args(argv)

    from test_conformance import CELLS, FMU_SETUP

    from servovalve.valves.registry import get_model, model_names

    if a.toy:
        import _toy_formulation as toy

        toy.register_toy()
        FMU_SETUP.append((str(ROOT / "tests"), toy.__name__, "register_toy"))
    models = ([get_model(s).name for s in a.models.split(",") if s.strip()] if a.models
              else model_names())
    out, secs = run_matrix(models, a.fast, a.component)
    text = markdown(models, list(CELLS), out, secs)
    print(text)
    if a.markdown:
        a.markdown.write_text(text)
    return 1 if any(v[0] == "FAIL" for v in out.values()) else 0


if __name__ == "__main__":
    raise SystemExit(main())
