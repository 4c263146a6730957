"""Node ``supervisor``: the phases, the hand-over, faults; the only publisher of ``motor/cmd``.

Wraps :class:`hubbeam_ros.control.supervisor.Supervisor`. Each sample, once
the encoder, strain and PSD readings and both stages' proposals of that
sample have arrived, it publishes (in this order) any stage requests on
``pointing/stage_request``, the command on ``motor/cmd``, and the status on
``pointing/status`` (every ``status_decimation`` samples and at every phase
change). ``/diagnostics`` carries its health once per ``diagnostics_period``.

A start request is acknowledged by the stage's own commands: the mode in
its ``StageCommand`` leaves ``idle``. When ``request_resend`` has passed
after a start and the stage still says ``idle`` (the request was lost on
the way: a reliable topic's queue overrun, a reader that came late), the
same request is sent again, counted as ``requests_resent`` on
``/diagnostics``, for as long as the supervisor wants that stage.

Services for the optics bench: ``point`` (hubbeam_msgs/srv/Point: aim the
spot at ``target_x`` on the PSD), ``stop``, ``reset_fault`` and ``excite``
(std_srvs/srv/Trigger; ``excite`` runs the identification experiment of
:mod:`hubbeam_ros.control.experiment` once the spot is held, its segments
shown on ``pointing/status``: phase ``excite``, a status at every segment).
"""

from __future__ import annotations

import math
import sys
from typing import Any, Mapping

from ..control.supervisor import PARAMS as SUPERVISOR_PARAMS
from ..control.supervisor import Supervisor
from ..parameters import ParamSpec
from . import messages as M
from .base import AgeStats, NodeComponent, Port, Publish, QOS_LATCHED, QOS_RELIABLE, QOS_SENSOR, SampleSync, ServicePort, rig_for

NODE_PARAMS = (
    ParamSpec("status_decimation", "int", "publish pointing/status every this many samples (and at each phase change)", 1, 100000),
    ParamSpec("diagnostics_period", "float", "period of /diagnostics", 0.01, 60.0, unit="s"),
    ParamSpec("request_resend", "float", "send a start request again when the stage still says idle this long after it",
              0.002, 10.0, unit="s"),
)
_INPUTS = ("encoder", "strain", "psd", "coarse/cmd", "fine/cmd")


class SupervisorNode(NodeComponent):
    node_name = "supervisor"
    subscribes = (
        Port("encoder", M.JOINT_STATE, QOS_SENSOR),
        Port("strain", M.STRAIN_GAUGES, QOS_SENSOR),
        Port("psd", M.PSD_SPOT, QOS_SENSOR),
        Port("coarse/cmd", M.STAGE_COMMAND, QOS_RELIABLE),
        Port("fine/cmd", M.STAGE_COMMAND, QOS_RELIABLE),
    )
    publishes = (
        Port("pointing/stage_request", M.STAGE_REQUEST, QOS_RELIABLE),
        Port("motor/cmd", M.MOTOR_COMMAND, QOS_RELIABLE),
        Port("pointing/status", M.POINTING_STATUS, QOS_LATCHED),
        Port("/diagnostics", M.DIAGNOSTIC_ARRAY, QOS_RELIABLE),
    )
    services = (
        ServicePort("point", M.POINT_SRV),
        ServicePort("stop", M.TRIGGER_SRV),
        ServicePort("reset_fault", M.TRIGGER_SRV),
        ServicePort("excite", M.TRIGGER_SRV),
    )
    parameters = SUPERVISOR_PARAMS + NODE_PARAMS

    def __init__(self, overrides: Mapping[str, Any] | None = None) -> None:
        super().__init__(overrides)
        self.rig = rig_for({})
        self.sup = Supervisor(self.rig, self._sup_params())
        self.sync = SampleSync(_INPUTS, int(round(self.rig.dt * 1e9)))
        self.samples = 0
        self.last_diag_ns: int | None = None
        self.fine_mode = ""
        self.dropped_reported = 0
        self.ages = {t: AgeStats() for t in _INPUTS}  # sample age of each input on arrival
        self.unacked: dict[str, tuple[int, Any]] = {}  # stage -> (stamp sent, the start request) not yet acted on
        self.requests_resent = 0

    def _sup_params(self) -> dict[str, Any]:
        names = {s.name for s in SUPERVISOR_PARAMS}
        return {k: v for k, v in self.params.items() if k in names}

    def on_parameters(self, changed: Mapping[str, Any]) -> None:
        # the supervisor reads its parameters at each step; a new target takes effect via point()
        self.sup.params.update({k: v for k, v in changed.items() if k in self.sup.params})

    def on_message(self, topic: str, msg: Any, now: int) -> Publish:
        if topic == "encoder":
            v = M.joint_state_values(msg)
            stamp, val = v.stamp_ns, v.angle
        elif topic == "strain":
            v = M.strain_gauges_values(msg)
            stamp, val = v.stamp_ns, (v.strain_a, v.strain_b)
        elif topic == "psd":
            v = M.psd_spot_values(msg)
            stamp, val = v.stamp_ns, (v.x, v.in_range)
        else:
            v = M.stage_command_values(msg)
            stamp, val = v.stamp_ns, (v.voltage, v.mode)
        self.ages[topic].add(now - stamp)
        out: Publish = []
        for s in self.sync.offer(topic, stamp, val):
            out += self._sample(s.stamp, s.values, s.missing)
        return out

    def _sample(self, stamp: int, got: Mapping[str, Any], missing: tuple = ()) -> Publish:
        t = stamp * 1e-9
        x, ok = got["psd"]
        sa, sb = got["strain"]
        cc, cmode = got["coarse/cmd"]
        fc, fmode = got["fine/cmd"]
        self.fine_mode = fmode
        n_tr0 = len(self.sup.transitions)
        # a reading or a stage command lost in transport is not fresh (None): the supervisor holds a
        # stage's last command, and its silence rules (sensor_timeout) decide what sustained loss means
        fresh = lambda topic, v: None if topic in missing else v  # noqa: E731
        u = self.sup.step(t, psd_valid=fresh("psd", ok), psd_x=fresh("psd", x if ok else None),
                          hub_angle=fresh("encoder", got["encoder"]), strain_a=fresh("strain", sa),
                          strain_b=fresh("strain", sb), coarse_cmd=fresh("coarse/cmd", cc),
                          fine_cmd=fresh("fine/cmd", fc),
                          fine_fallback=(fmode == "fallback"), coarse_done=(cmode == "done"))
        out: Publish = self._resend(stamp, {"coarse": cmode, "fine": fmode})
        for rq in self.sup.take_requests():
            m = M.stage_request(stamp, rq.action, rq.stage, rq.reason, rq.hub_angle, rq.u_applied, rq.target_x,
                                rq.target_angle)
            out.append(("pointing/stage_request", m))
            if rq.action == "start":
                self.unacked[rq.stage] = (stamp, m)
            else:
                self.unacked.pop(rq.stage, None)
        out.append(("motor/cmd", M.motor_command(stamp, u)))
        self.samples += 1
        # a status at every transition (an experiment's segments are EXCITE -> EXCITE) and every decimation
        if len(self.sup.transitions) != n_tr0 or self.samples % self.params["status_decimation"] == 0:
            out.append(("pointing/status", self._status(stamp, u)))
        if self.last_diag_ns is None or stamp - self.last_diag_ns >= self.params["diagnostics_period"] * 1e9 - 1:
            self.last_diag_ns = stamp
            out.append(("/diagnostics", self._diagnostics(stamp)))
        return out

    def _resend(self, stamp: int, modes: Mapping[str, str]) -> Publish:
        """Start requests whose stage still says idle after ``request_resend``: sent again (a lost message)."""
        out: Publish = []
        wait = self.params["request_resend"] * 1e9
        active = self.sup.active if self.unacked else None
        for stage, (sent, m) in list(self.unacked.items()):
            if modes.get(stage, "idle") != "idle" or active != stage:
                del self.unacked[stage]  # acted on, or no longer wanted
            elif stamp - sent >= wait - 1:
                self.unacked[stage] = (stamp, m)
                self.requests_resent += 1
                out.append(("pointing/stage_request", m))
        return out

    def _status(self, stamp: int, u: float) -> Any:
        s = self.sup.status()
        psd_x = s["psd_x"] if s["psd_x"] is not None else math.nan
        return M.pointing_status(stamp, s["phase"], s["detail"], psd_x, bool(s["psd_valid"]), bool(s["in_spec"]),
                                 float(getattr(self.sup, "_hub", math.nan)), u, float(s["time_in_phase"]),
                                 float(s["target_x"]), s["active"] or "", self.fine_mode if s["active"] == "fine" else "")

    def _diagnostics(self, stamp: int) -> Any:
        s = self.sup.status()
        level = "error" if s["phase"] == "fault" else "ok"
        msg = s["fault_reason"] or s["detail"]
        vals = {"phase": s["phase"], "in_spec": s["in_spec"], "target_x": s["target_x"],
                "last_command_v": f"{s['last_command']:.4f}", "samples_complete": self.sync.complete,
                "samples_dropped": self.sync.dropped, "messages_late": self.sync.late,
                "psd_invalid_readings": self.sup.psd_invalid, "loop_recoveries": self.sup.recoveries,
                "strain_brakes": self.sup.strain_brakes, "strain_limit_brakes": self.sup.strain_limit_brakes,
                "stage_silent_events": self.sup.stage_silent_events,
                "experiments_done": self.sup.experiments_done,
                "experiments_aborted": len(self.sup.experiments_aborted),
                **{f"nonfinite_{k}": n for k, n in self.sup.nonfinite.items()},
                "requests_resent": self.requests_resent,
                **{f"held_{k.replace('/', '_')}": n for k, n in self.sync.filled.items()}}
        for k, a in self.ages.items():
            vals.update(a.summary(f"age_{k.replace('/', '_')}"))
        lost = self.sync.dropped + self.sync.held
        if lost > self.dropped_reported and level == "ok":
            level = "warn"
            msg = f"{lost - self.dropped_reported} samples ridden through with a lost reading held; {msg}"
        self.dropped_reported = lost
        return M.diagnostic_array(stamp, [("hubbeam: pointing supervisor", level, msg, vals, "hubbeam")])

    def on_service(self, name: str, request: Any, now: int) -> Any:
        if name == "point":
            ok, text = self.sup.point(request.target_x)
            return M.point_response(ok, text)
        if name == "stop":
            ok, text = self.sup.stop()
        elif name == "reset_fault":
            ok, text = self.sup.reset_fault()
        elif name == "excite":
            ok, text = self.sup.excite()
        else:
            return super().on_service(name, request, now)
        return M.trigger_response(ok, text)


def main(args=None) -> int:
    from ..runtime.rclpy_binding import run_component

    return run_component(SupervisorNode, args)


if __name__ == "__main__":
    sys.exit(main())
