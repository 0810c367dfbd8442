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
    """Collects the plans a bridge publishes on swam/plan (or on `key`, each read by `_received`)."""

    def __init__(self, session, key: str | None = None):
        self.plans: list[ReceivedPlan] = []
        self._lock = threading.Lock()
        self._subscriber = session.declare_subscriber(key or channels.zenoh_key(channels.PLAN), self._on_plan)

    def _received(self, payload: bytes) -> ReceivedPlan:
        plan = Plan.FromString(payload)
        return ReceivedPlan(
            from_timestamp(plan.source_stamp),
            time.perf_counter(),
            plan.planning_latency_s,
            plan.frames_dropped,
            {part.name: part.seconds for part in plan.time_breakdown},
        )

    def _on_plan(self, sample) -> None:
        received = self._received(sample.payload.to_bytes())
        with self._lock:
            self.plans.append(received)

    def take(self) -> list[ReceivedPlan]:
        with self._lock:
            plans, self.plans = self.plans, []
        return plans

    def undeclare(self) -> None:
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

    def bridge_latencies(self) -> list[float]:
        return [p.bridge_latency_s for p in self.plans if p.bridge_latency_s == p.bridge_latency_s]  # not NaN

    def summary(self) -> dict:
        return {
            "input_hz": self.hz,
            "frames": self.sent,
            "plans": len(self.plans),
            "plans_per_s": round(len(self.plans) / self.seconds, 3) if self.seconds else 0.0,
            "dropped": self.dropped,
            "latency_median_s": round(statistics.median(self.latencies), 4) if self.latencies else None,
            "latency_p90_s": round(percentile(self.latencies, 0.9), 4) if self.latencies else None,
            "bridge_median_s": round(statistics.median(bridge), 4) if (bridge := self.bridge_latencies()) else None,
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


class Ros2PlanListener(PlanListener):
    """Collects the nav_msgs/Path plans a `swam live --ros2` bridge publishes (stamped like the image each answers;
    a Path carries neither the bridge's own latency nor its parts)."""

    def __init__(self, session, topics):
        self.topics = topics
        super().__init__(session, topics.output_keys()[0])

    def _received(self, payload: bytes) -> ReceivedPlan:
        stamp, _, _ = self.topics.codec.read_path(payload)
        return ReceivedPlan(stamp, time.perf_counter(), float("nan"), 0, {})


def measure_ros2_rate(session, topics, frames: list, hz: float, seconds: float, listener: Ros2PlanListener):
    """Camera frames (foxglove.CompressedImage messages) sent at `hz` for `seconds` as a ROS 2 camera driver sends
    them, each with the frame 8 later as the goal, and every plan timed as `measure_rate` times it; the frames the
    bridge dropped are those without a plan."""
    from swam_pipeline.mcap_io import to_timestamp

    listener.take()
    camera = session.declare_publisher(topics.image_key(channels.CAMERA_IMAGE))
    goal = session.declare_publisher(topics.image_key(channels.GOAL_IMAGE))
    sent_at: dict[int, float] = {}
    began = time.perf_counter()
    sent = 0
    try:
        while time.perf_counter() - began < seconds:
            frame = frames[sent % len(frames)]
            stamp = time.time_ns()  # unique a frame, so that each plan finds its frame
            frame.timestamp.CopyFrom(to_timestamp(stamp))
            topics.put_image(goal, frames[(sent + 8) % len(frames)], 1)
            sent_at[stamp] = time.perf_counter()
            topics.put_image(camera, frame, 0)
            sent += 1
            time.sleep(max(0.0, began + sent / hz - time.perf_counter()))
        elapsed = time.perf_counter() - began
        time.sleep(LAST_PLAN_WAIT_S)
    finally:
        camera.undeclare()
        goal.undeclare()
    plans = [p for p in listener.take() if p.source_stamp_ns in sent_at]
    latencies = [p.arrived - sent_at[p.source_stamp_ns] for p in plans]
    return RateMeasurement(hz, sent, elapsed, plans, latencies, sent - len(plans))
