"""How fast a live bridge plans: camera frames replayed at a camera's rate, each plan timed from the moment its frame
was published to the moment the plan came back, and where its time went inside the bridge.

    listener = PlanListener(session)                 # a zenoh session connected to the bridge
    measured = measure_rate(session, reader, hz=10, seconds=15, listener=listener)
    print(measured.summary())    # plans/s, dropped frames, latency median and p90, the bridge's parts
"""

from __future__ import annotations

import statistics
import threading
import time
from dataclasses import dataclass, field

from swam_pipeline import channels
from swam_pipeline.live import ReplayOptions, replay
from swam_pipeline.mcap_io import ChannelReader, from_timestamp
from swam_pipeline.proto.swam.plan_pb2 import Plan

# The parts of a plan's time in the bridge (LiveBridge's time_breakdown), in the order they come.
PART_ORDER = ["receive", "queue", "depth", "encode", "denoise", "vgar", "decode"]
# After the replay stops, how long the plan of the last frame has to come back.
LAST_PLAN_WAIT_S = 1.0


def percentile(values: list[float], q: float) -> float:
    """The q-th quantile (0-1) of `values` by the nearest lower rank; NaN of none."""
    ordered = sorted(values)
    return ordered[int(q * (len(ordered) - 1))] if ordered else float("nan")


@dataclass
class ReceivedPlan:
    source_stamp_ns: int  # the camera frame's stamp it answers
    arrived: float  # perf_counter on arrival
    bridge_latency_s: float  # the bridge's own: from the frame's arrival to the plan going out
    frames_dropped: int  # the bridge's count so far
    parts: dict[str, float]


class PlanListener:
    """Collects the plans a bridge publishes on swam/plan."""

    def __init__(self, session):
        self.plans: list[ReceivedPlan] = []
        self._lock = threading.Lock()
        self._subscriber = session.declare_subscriber(channels.zenoh_key(channels.PLAN), self._on_plan)

    def _on_plan(self, sample) -> None:
        plan = Plan.FromString(sample.payload.to_bytes())
        received = ReceivedPlan(
            from_timestamp(plan.source_stamp),
            time.perf_counter(),
            plan.planning_latency_s,
            plan.frames_dropped,
            {part.name: part.seconds for part in plan.time_breakdown},
        )
        with self._lock:
            self.plans.append(received)

    def take(self) -> list[ReceivedPlan]:
        with self._lock:
            plans, self.plans = self.plans, []
        return plans

    def close(self) -> None:
        self._subscriber.undeclare()


@dataclass
class RateMeasurement:
    hz: float
    sent: int
    seconds: float
    plans: list[ReceivedPlan]
    latencies: list[float]  # publication of the frame -> arrival of its plan
    dropped: int
    part_medians: dict[str, float] = field(default_factory=dict)

    def summary(self) -> dict:
        return {
            "input_hz": self.hz,
            "frames": self.sent,
            "plans": len(self.plans),
            "plans_per_s": round(len(self.plans) / self.seconds, 3) if self.seconds else 0.0,
            "dropped": self.dropped,
            "latency_median_s": round(statistics.median(self.latencies), 4) if self.latencies else None,
            "latency_p90_s": round(percentile(self.latencies, 0.9), 4) if self.latencies else None,
            "bridge_median_s": round(statistics.median(p.bridge_latency_s for p in self.plans), 4)
            if self.plans
            else None,
            "bridge_parts_median_s": {k: round(v, 4) for k, v in self.part_medians.items()},
        }


def measure_rate(session, reader: ChannelReader, hz: float, seconds: float, listener: PlanListener) -> RateMeasurement:
    """Replay `reader`'s camera frames (with their goal and depth) at `hz` for `seconds` into the bridge `session`
    reaches, and time every plan that comes back."""
    listener.take()
    sent_at: dict[int, float] = {}
    stop = threading.Event()
    timer = threading.Timer(seconds, stop.set)
    timer.start()
    began = time.perf_counter()
    sent = replay(
        session,
        reader,
        ReplayOptions(hz=hz, loops=1000),
        stop,
        on_frame=lambda stamp, at: sent_at.__setitem__(stamp, at),
    )
    elapsed = time.perf_counter() - began
    time.sleep(LAST_PLAN_WAIT_S)
    timer.cancel()
    plans = listener.take()
    latencies = [p.arrived - sent_at[p.source_stamp_ns] for p in plans if p.source_stamp_ns in sent_at]
    dropped = plans[-1].frames_dropped - plans[0].frames_dropped if len(plans) > 1 else 0
    parts: dict[str, list[float]] = {}
    for plan in plans:
        for name, value in plan.parts.items():
            parts.setdefault(name, []).append(value)
    order = {name: i for i, name in enumerate(PART_ORDER)}
    medians = {name: statistics.median(parts[name]) for name in sorted(parts, key=lambda n: order.get(n, len(order)))}
    return RateMeasurement(hz, sent, elapsed, plans, latencies, dropped, medians)
