"""Score of a cosmic-ray session: killed / run (skipped mutations left out) and the survivors,
one line each (line: - old / + new), for docs/testing.md.

    python scripts/mutants_score.py SESSION.sqlite
"""

from __future__ import annotations

import sys
from collections import Counter

from cosmic_ray.work_db import WorkDB, use_db
from cosmic_ray.work_item import TestOutcome, WorkerOutcome


def main(argv: list[str]) -> int:
    counts: Counter = Counter()
    survivors = []
    with use_db(argv[0], WorkDB.Mode.open) as db:
        for item, result in db.completed_work_items:
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                counts["skipped"] += 1
            elif result.worker_outcome != WorkerOutcome.NORMAL:  # timeout, exception: killed
                counts["killed"] += 1
            elif result.test_outcome == TestOutcome.SURVIVED:
                counts["survived"] += 1
                diff = [ln for ln in (result.diff or "").splitlines()
                        if ln[:1] in "+-" and not ln.startswith(("+++", "---"))]
                survivors.append((item.mutations[0].start_pos[0], item.job_id, diff))
            else:
                counts["killed"] += 1
        pending = db.num_work_items - db.num_results
    run = counts["killed"] + counts["survived"]
    print(f"run {run} (skipped {counts['skipped']}, pending {pending}): killed {counts['killed']}, "
          f"survived {counts['survived']}, score {counts['killed'] / max(run, 1):.1%}")
    for line, job, diff in sorted(survivors):
        print(f"  L{line} {job[:8]}: " + "  =>  ".join(d.strip() for d in diff))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
