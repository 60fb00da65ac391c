#!/usr/bin/env python3
"""Run a zenoh router from a config file with the eclipse-zenoh Python package alone.

    python deploy/zenoh_router.py CONFIG [--listen EP]...

For trying the configs in deploy/ without the `swarm` CLI (and for tests/test_acl.py):
`swarm router --zenoh-config CONFIG` is the same thing for a real run, and `zenohd -c CONFIG`
where zenohd is installed. Prints one line `ready <zid> <endpoint>...` on stdout once the
router listens, then runs until SIGTERM or SIGINT and exits 0. A config zenoh rejects
exits 2 with zenoh's message on stderr.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

import zenoh


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="zenoh_router.py", description=__doc__.split("\n\n")[0])
    p.add_argument("config", help="zenoh config file (.json5, .json or .yaml)")
    p.add_argument("--listen", action="append", help="override listen/endpoints (repeatable)")
    a = p.parse_args(argv)
    zenoh.init_log_from_env_or("warn")  # RUST_LOG overrides, e.g. RUST_LOG=info
    try:
        conf = zenoh.Config.from_file(a.config)
        conf.insert_json5("mode", '"router"')
        if a.listen:
            conf.insert_json5("listen/endpoints", json.dumps(a.listen))
        session = zenoh.open(conf)
    except zenoh.ZError as e:
        print(f"zenoh_router.py: {a.config}: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        print("ready", session.zid(), *json.loads(conf.get_json("listen/endpoints") or "[]"), flush=True)
        while not stop.wait(0.2):
            pass
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
