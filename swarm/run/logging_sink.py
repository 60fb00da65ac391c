"""The in-process run's recorder: the same MCAP layout the world-sim writes for a
distributed run (raw bus messages by key, the Foxglove scene, the JSON step report)."""

from __future__ import annotations

from swarm.scenario import Scenario
from worldsim.recorder import Recorder
from worldsim.viewer import ViewerModel


class LogSink:
    def __init__(self, path: str, scenario: Scenario, run: str) -> None:
        self.recorder = Recorder(path, scenario_text=scenario.text, scenario_name=scenario.name, run=run).open()
        self.viewer = ViewerModel(scenario)

    def sink(self, key: str, data: bytes, t_ns: int) -> None:
        self.recorder.record_raw(key, data, t_ns)

    def on_step(self, k: int, res, agents, targets) -> None:
        t_ns = res.report.t_ns
        vis, net = self.viewer.weights(res.waypoints, targets)
        self.recorder.record_viewer(k, t_ns, res.waypoints, targets, vis, net, self.viewer.band)
        self.recorder.record_report_json(res.report.to_dict(), t_ns)
        self.recorder.flush()

    def close(self) -> None:
        self.recorder.close()
