"""Mark the work items of a cosmic-ray session outside the named functions as skipped.

    python scripts/mutants_filter.py SESSION.sqlite MODULE.py [FUNCTION ...]

No FUNCTION: nothing is skipped (the whole module is mutated). With functions (top-level
functions or Class.method), only mutations whose start line lies inside one of them are run;
scripts/mutants.sh uses it for the modules whose guarantees are one function of a larger file
(swarm/bus.py: key_matches)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

from cosmic_ray.work_db import WorkDB, use_db
from cosmic_ray.work_item import WorkerOutcome, WorkResult


def spans(module: Path, names: list[str]) -> list[tuple[int, int]]:
    tree = ast.parse(module.read_text())
    found = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            found[node.name] = (node.lineno, node.end_lineno)
        elif isinstance(node, ast.ClassDef):
            found[node.name] = (node.lineno, node.end_lineno)
            for sub in node.body:
                if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    found[f"{node.name}.{sub.name}"] = (sub.lineno, sub.end_lineno)
    missing = [n for n in names if n not in found]
    if missing:
        sys.exit(f"{module}: no function {', '.join(missing)}")
    return [found[n] for n in names]


def reset_survivors(session: str) -> int:
    """Forget the results of the surviving mutants, so that `cosmic-ray exec` runs them again
    (after new tests: scripts/mutants.sh --survivors MODULE)."""
    import sqlite3

    con = sqlite3.connect(session)
    with con:
        n = con.execute("DELETE FROM work_results WHERE test_outcome = 'SURVIVED'").rowcount
    con.close()
    print(f"mutants_filter: {n} survivors to run again")
    return 0


def main(argv: list[str]) -> int:
    if argv[0] == "--reset-survivors":
        return reset_survivors(argv[1])
    session, module, names = argv[0], Path(argv[1]), argv[2:]
    if not names:
        return 0
    keep = spans(module, names)
    skipped = 0
    with use_db(session, WorkDB.Mode.open) as db:
        for item in db.work_items:
            line = item.mutations[0].start_pos[0]
            if not any(lo <= line <= hi for lo, hi in keep):
                db.set_result(item.job_id, WorkResult(worker_outcome=WorkerOutcome.SKIPPED))
                skipped += 1
    print(f"mutants_filter: {skipped} mutations outside {', '.join(names)} skipped")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
