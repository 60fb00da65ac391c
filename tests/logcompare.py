"""Comparing two run logs message by message (tests/test_one_path.py): the channels modulo
the run prefix, the order, the offsets from the start, the decoded payloads to a tolerance,
measured durations left out."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from swarm import protocol as P
from worldsim.logtools import iter_messages, log_metadata

MEASURED = frozenset({"solve_ms", "solver_ms", "data_age_ms"})  # durations a run measures


@dataclass(frozen=True)
class Entry:
    topic: str  # run prefix replaced by swarm/RUN
    encoding: str
    offset_ns: int  # log time - the run's start
    payload: Any  # decoded, times as offsets, measured durations dropped


def _times(value: Any, start_ns: int, prefix: str) -> Any:
    """``value`` with every time an offset from the start and the run prefix replaced."""
    if isinstance(value, dict):
        return {k: (_offset(v, start_ns) if k in ("t_ns", "timestamp") else _times(v, start_ns, prefix))
                for k, v in value.items() if k not in MEASURED}
    if isinstance(value, (list, tuple)):
        return [_times(v, start_ns, prefix) for v in value]
    if isinstance(value, str):
        return value.replace(prefix, "swarm/RUN/")
    return value


def _offset(time: Any, start_ns: int) -> Any:
    """A time (int ns or Foxglove's {sec, nsec}) as nanoseconds from the start."""
    if isinstance(time, dict) and set(time) == {"sec", "nsec"}:
        return time["sec"] * 1_000_000_000 + time["nsec"] - start_ns
    return time - start_ns if isinstance(time, int) else time


def _payload(encoding: str, data: bytes, start_ns: int, prefix: str) -> Any:
    if encoding == "json":
        return _times(json.loads(data), start_ns, prefix)
    try:
        return _times(P.decode(data).to_dict(), start_ns, prefix)
    except P.ProtocolError:
        return data


def entries(path) -> tuple[dict[str, str], list[Entry]]:
    """The log's metadata and its messages as Entries, in file order."""
    meta = log_metadata(path)
    start, prefix = int(meta["start_ns"]), f"swarm/{meta['run']}/"
    return meta, [Entry(m.topic.replace(prefix, "swarm/RUN/"), m.message_encoding,
                        m.log_time - start, _payload(m.message_encoding, m.data, start, prefix))
                  for m in iter_messages(path)]


def differences(a: Any, b: Any, atol: float, where: str = "") -> list[str]:
    """Where two decoded payloads differ (numbers to ``atol``); empty if they agree."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{where}: keys {sorted(set(a) ^ set(b))}"]
        return [d for k in a for d in differences(a[k], b[k], atol, f"{where}.{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: {len(a)} vs {len(b)} items"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, atol, f"{where}[{i}]")]
    if isinstance(a, float) or isinstance(b, float):
        ok = isinstance(a, (int, float)) and isinstance(b, (int, float)) and (
            math.isclose(a, b, rel_tol=0, abs_tol=atol) or (math.isnan(a) and math.isnan(b)))
        return [] if ok else [f"{where}: {a!r} vs {b!r}"]
    return [] if a == b else [f"{where}: {a!r} vs {b!r}"]
