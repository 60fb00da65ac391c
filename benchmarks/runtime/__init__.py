"""The runtime benchmark (benchmarks/bench_runtime.py), one job per module:

- common.py    the step length, the roles, stderr logging, percentiles, a free port
- run.py       one team size: the scenario, `swarm up` launched, watched and stopped
- procs.py     the run's processes sampled every second (psutil) and summarised
- bus.py       our own zenoh listener and what it heard (reports, waypoints, poses)
- logs.py      the notable lines of the roles' process logs
- report.py    the markdown table, the goals and the generated part of docs/runtime.md
- costs.py     --costs: one agent's CPU and the coordinator's fan-out, in isolation
"""
