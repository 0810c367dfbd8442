"""Live planning over zenoh: camera frames and a goal in, plans out, every message recorded.

Keys are the registry's topics under "swam" (channels.zenoh_key): the bridge subscribes
swam/camera/image and swam/goal/image (foxglove.CompressedImage), swam/camera/depth and
swam/goal/depth (foxglove.RawImage 32FC1, metric) for depth models without an estimator, and
swam/robot/pose (recorded only); it publishes swam/plan (swam.Plan) and optionally swam/plan/rgb.

Planning runs on one worker thread. When it is slower than the camera the latest frame wins: a
frame replaced before the worker took it is dropped and counted. zenoh does not order messages
across keys, so a frame is planned towards the goal that is set when its planning starts, and a
frame that arrives before any goal waits for one. A payload that cannot be used
(not the expected message, an oversized or undecodable image) is logged and skipped; the
bridge keeps running.
"""

from __future__ import annotations

import collections
import ctypes
import ctypes.util
import json
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Iterable, Iterator

import numpy as np
import zenoh
from google.protobuf.message import DecodeError, Message

from swam_pipeline import channels
from swam_pipeline.depth.base import METRIC_DEPTH, DepthBackend, to_model_depth
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter, from_timestamp
from swam_pipeline.messages import (
    MAX_IMAGE_PIXELS,
    PLAN_STEP_PERIOD_NS,
    ImageError,
    compressed_image,
    depth_array,
    encode_jpeg,
    image_format,
    plan_message,
    read_image,
)

if TYPE_CHECKING:
    from swam_pipeline.planner import Planner
    from swam_pipeline.ros2 import Ros2Topics

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MAX_PAYLOAD_BYTES = 16 * 2**20
OTHER_SUBSCRIBERS_GRACE_S = 2.0
INPUTS = (channels.CAMERA_IMAGE, channels.CAMERA_DEPTH, channels.GOAL_IMAGE, channels.GOAL_DEPTH, channels.ROBOT_POSE)
# Samples waiting per input key while the bridge handles one.
INPUT_QUEUE = 4
# Payloads are handled on several threads, each allocating from its own glibc arena, and the blocks freed after a
# payload of a few MB stay in those arenas: without handing them back, 280 depth maps of 8 MB left the bridge 1.5 GB
# larger.
RELEASE_AFTER_BYTES = 2**20


def _allocator_trim() -> Callable[[], None]:
    library = ctypes.util.find_library("c")
    trim = getattr(ctypes.CDLL(library), "malloc_trim", None) if library else None
    return (lambda: trim(0)) if trim is not None else (lambda: None)


release_freed_memory = _allocator_trim()


def zenoh_config(
    listen: Iterable[str] = (), connect: Iterable[str] = (), config_file: str | None = None
) -> zenoh.Config:
    """A peer that listens on `listen` and dials `connect`; scouting off unless a config file says otherwise."""
    listen, connect = list(listen), list(connect)
    if config_file:
        config = zenoh.Config.from_file(str(config_file))
    else:
        config = zenoh.Config()
        config.insert_json5("mode", '"peer"')
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("scouting/gossip/enabled", "false")
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(connect))
    return config


class PayloadError(ValueError):
    """A live message that cannot be used; the text says why and `reason` names the kind of fault (for the counts)."""

    def __init__(self, text: str, reason: str = "unusable"):
        super().__init__(text)
        self.reason = reason


def check_payload_size(payload: bytes) -> None:
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise PayloadError(f"{len(payload)} bytes, over the {MAX_PAYLOAD_BYTES} byte limit", "too large")


def parse_payload(payload: bytes, encoding: str, channel: channels.Channel) -> Message:
    check_payload_size(payload)
    schema = encoding.partition(";")[2]
    if schema and schema != channel.schema_name:
        raise PayloadError(f"a {schema} message; expected {channel.schema_name}", "wrong schema")
    message = channel.message_type()
    try:
        message.ParseFromString(payload)
    except DecodeError:
        raise PayloadError(f"not a serialized {channel.schema_name}", "not protobuf") from None
    return message


def image_of(message) -> np.ndarray:
    """RGB of a foxglove.CompressedImage, refusing oversized and undecodable images before they cost memory
    (read_image), and one whose format does not name its data (a payload cut inside its format field would be
    recorded as an image Foxglove's readers refuse)."""
    actual = image_format(message.data)
    if message.format != actual:
        raise PayloadError(
            f"format {message.format!r} does not name its data ({actual or 'not jpeg or png'})", "bad image"
        )
    try:
        return read_image(message.data)
    except ImageError as error:
        raise PayloadError(f"{error} (format {message.format!r})", "bad image") from None


def depth_of(message) -> np.ndarray:
    if message.width * message.height > MAX_IMAGE_PIXELS:
        raise PayloadError(
            f"a {message.width}x{message.height} depth map, over the {MAX_IMAGE_PIXELS} pixel limit", "bad depth"
        )
    try:
        return depth_array(message)
    except ValueError as error:
        raise PayloadError(f"unusable depth map ({error})", "bad depth") from None


@dataclass
class Observation:
    stamp_ns: int
    arrived: float  # perf_counter when the image was accepted (parsed and decoded)
    rgb: np.ndarray
    depth: np.ndarray | None = None  # normalised inverse depth, once known
    received: float = 0.0  # perf_counter when its sample came off zenoh's queue (before parsing)


@dataclass
class BridgeStats:
    frames: int = 0  # camera frames accepted
    planned: int = 0
    dropped: int = 0  # replaced by a newer frame before planning
    without_goal: int = 0  # replaced by a newer frame while no goal was set yet
    failed: int = 0  # planning raised
    rejected: collections.Counter = field(default_factory=collections.Counter)  # (key, reason) -> unusable payloads
    publish_s: float = 0.0  # sending and recording the plans, in all

    def describe(self) -> str:
        rejected = sum(self.rejected.values())
        detail = (
            f" ({', '.join(f'{k} {reason}: {n}' for (k, reason), n in sorted(self.rejected.items()))})"
            if rejected
            else ""
        )
        return (
            f"{self.frames} camera frames, {self.planned} plans, {self.dropped} frames dropped (a newer one arrived "
            f"first), "
            f"{self.without_goal} replaced before any goal was set, {rejected} payloads rejected{detail}"
            + (f", {self.failed} plans failed" if self.failed else "")
            + (f", {1e3 * self.publish_s / self.planned:.1f} ms a plan to publish and record" if self.planned else "")
        )


# The depth maps kept waiting for their image, per stream (camera, goal): at most this many bytes, none older than
# this many seconds (zenoh orders nothing across keys, but a frame's image comes within a frame period or two).
DEPTH_BUFFER_BYTES = 16 * 2**20
DEPTH_WAIT_S = 2.0


class _DepthPairing:
    """Images waiting for the depth map with their stamp, and depth maps waiting for their image (at most
    `keep_bytes` of them and none older than `keep_s`, the oldest dropped first)."""

    def __init__(self, keep_bytes: int = DEPTH_BUFFER_BYTES, keep_s: float = DEPTH_WAIT_S):
        # stamp -> (arrival on the monotonic clock, depth), in order of arrival
        self.depth_by_stamp: collections.OrderedDict[int, tuple[float, np.ndarray]] = collections.OrderedDict()
        self.waiting: Observation | None = None
        self.keep_bytes, self.keep_s, self.bytes = keep_bytes, keep_s, 0

    def add_depth(self, stamp_ns: int, depth: np.ndarray, now: float | None = None) -> Observation | None:
        now = time.monotonic() if now is None else now
        self._forget_stale(now)
        if self.waiting is not None and self.waiting.stamp_ns == stamp_ns:
            observation, self.waiting = self.waiting, None
            observation.depth = depth
            return observation
        self._pop(stamp_ns)
        self.depth_by_stamp[stamp_ns] = now, depth
        self.bytes += depth.nbytes
        while self.bytes > self.keep_bytes and self.depth_by_stamp:
            self._pop(next(iter(self.depth_by_stamp)))
        return None

    def _forget_stale(self, now: float) -> None:
        while self.depth_by_stamp and next(iter(self.depth_by_stamp.values()))[0] < now - self.keep_s:
            self._pop(next(iter(self.depth_by_stamp)))

    def _pop(self, stamp_ns: int) -> np.ndarray | None:
        _, depth = self.depth_by_stamp.pop(stamp_ns, (None, None))
        if depth is not None:
            self.bytes -= depth.nbytes
        return depth

    def add_image(
        self, observation: Observation, now: float | None = None
    ) -> tuple[Observation | None, Observation | None]:
        """(complete observation or None, the earlier waiting image this one replaces or None)."""
        self._forget_stale(time.monotonic() if now is None else now)
        depth = self._pop(observation.stamp_ns)
        if depth is not None:
            observation.depth = depth
            return observation, None
        replaced, self.waiting = self.waiting, observation
        return None, replaced


class LiveBridge:
    """Subscribes camera frames and the goal on a zenoh session, plans on a worker thread, publishes plans."""

    def __init__(
        self,
        session: zenoh.Session,
        planner: "Planner",
        recorder: ChannelWriter | None = None,
        *,
        depth_backend: DepthBackend | None = None,
        publish_frames: bool = False,
        seed: int = 0,
        log: Callable[[str], None] = print,
        ros2: "Ros2Topics | None" = None,
        spin_s: float = 0.0,
    ):
        self.session, self.planner, self.recorder = session, planner, recorder
        # Without a backend given, the checkpoint's own estimator (planner.json); a model trained on a dataset's own
        # depth has none.
        self.depth_backend = depth_backend if depth_backend is not None else planner.depth_backend
        self.publish_frames, self.seed, self.log = publish_frames, seed, log
        # After a plan, the planner thread polls for the next frame this long before it sleeps: a core that idled
        # between frames plans the next one up to 1.5x slower (measured, docs/results.md "Live at the camera's rate").
        self.spin_s = spin_s
        self.streamed_depth = planner.model.config.use_depth and self.depth_backend is None
        self.ros2 = ros2
        if ros2 is not None and self.streamed_depth:
            raise ValueError(
                "this checkpoint plans with depth and has no estimator: over ROS 2 give it one (--depth-backend)"
            )
        self.inputs = (channels.CAMERA_IMAGE, channels.GOAL_IMAGE) if ros2 is not None else INPUTS
        self.keys = (
            {c: ros2.input_key(c) for c in self.inputs}
            if ros2 is not None
            else {c: channels.zenoh_key(c) for c in INPUTS}
        )
        self.stats = BridgeStats()
        self._lock = threading.Condition()
        self._record_lock = threading.Lock()
        self._latest: Observation | None = None
        self._goal: Observation | None = None
        self._camera_depth, self._goal_depth = _DepthPairing(), _DepthPairing()
        self._stopping = False
        self._plan_publisher = session.declare_publisher(
            channels.zenoh_key(channels.PLAN), encoding=channels.zenoh_encoding(channels.PLAN)
        )
        self._rgb_publisher = session.declare_publisher(
            channels.zenoh_key(channels.PLAN_RGB), encoding=channels.zenoh_encoding(channels.PLAN_RGB)
        )
        self._ros2_publishers = ros2.declare_publishers(session) if ros2 is not None else None
        self._worker = threading.Thread(target=self._plan_loop, name="swam-live-planner", daemon=True)
        self._worker.start()
        # A bounded queue per key, read by a thread of ours: a callback's queue (zenoh runs Python callbacks on a
        # thread of its own) is unbounded, and a publisher faster than the bridge grew it by 1.8 GB. A full queue holds
        # zenoh's reception back, so the publisher's congestion control decides what is dropped, never this end.
        self._subscribers = [
            session.declare_subscriber(self.keys[c], zenoh.handlers.FifoChannel(INPUT_QUEUE)) for c in self.inputs
        ]
        self._readers = [
            threading.Thread(target=self._read, args=(c, s), name=f"swam-live-{c.topic}", daemon=True)
            for c, s in zip(self.inputs, self._subscribers)
        ]
        for reader in self._readers:
            reader.start()

    # --- inputs (a thread per key: keep them light) ---

    def _read(self, channel: channels.Channel, subscriber) -> None:
        for sample in subscriber:  # ends when the subscriber is undeclared
            received = time.perf_counter()
            payload = sample.payload.to_bytes()
            size = len(payload)
            self._handle(channel, payload, str(sample.encoding), str(sample.key_expr), received)
            del payload, sample
            if size >= RELEASE_AFTER_BYTES:
                release_freed_memory()

    def _handle(
        self, channel: channels.Channel, payload: bytes, encoding: str, key: str = "", received: float = 0.0
    ) -> None:
        try:
            if self.ros2 is not None:
                message, typename = self.ros2.parse(payload, key, channel)
            else:
                message = parse_payload(payload, encoding, channel)
            self._accept(channel, message, received)
            # Only what was accepted is recorded: the recording's typed channels hold valid messages only.
            self._record(channel, message)
            if self.ros2 is not None:
                self._record_ros2(self.ros2.topic_of(channel), typename, payload)
        except PayloadError as error:
            self._reject(channel, error.reason, str(error))
        except Exception as error:  # a bug or a hostile payload must not take the bridge down
            self._reject(channel, "error", f"{type(error).__name__}: {error}")

    def _reject(self, channel: channels.Channel, reason: str, text: str) -> None:
        key = self.keys[channel]
        with self._lock:
            self.stats.rejected[key, reason] += 1
            count = sum(n for (k, _), n in self.stats.rejected.items() if k == key)
        if count <= 10 or count % 100 == 0:
            self.log(f"skipped a message on {key}: {text} ({count} so far)")

    def _accept(self, channel: channels.Channel, message, received: float = 0.0) -> None:
        if channel is channels.ROBOT_POSE:
            return
        stamp = from_timestamp(message.timestamp)
        if channel in (channels.CAMERA_DEPTH, channels.GOAL_DEPTH):
            metric = depth_of(message)  # checked even when not needed: only valid depth maps are recorded
            if not self.streamed_depth:  # recorded, never held waiting for an image it is not needed for
                return
            depth = to_model_depth(metric[None], METRIC_DEPTH)[0]
            pairing = self._camera_depth if channel is channels.CAMERA_DEPTH else self._goal_depth
            with self._lock:
                complete = pairing.add_depth(stamp, depth)
            if complete is not None:
                self._complete(channel is channels.CAMERA_DEPTH, complete)
            return
        rgb = image_of(message)
        observation = Observation(stamp, time.perf_counter(), rgb, received=received or time.perf_counter())
        is_camera = channel is channels.CAMERA_IMAGE
        if not self.streamed_depth:
            self._complete(is_camera, observation)
            return
        with self._lock:
            complete, replaced = (self._camera_depth if is_camera else self._goal_depth).add_image(observation)
            if is_camera and replaced is not None:
                self.stats.dropped += 1
        if complete is not None:
            self._complete(is_camera, complete)

    def _complete(self, is_camera: bool, observation: Observation) -> None:
        with self._lock:
            if is_camera:
                self.stats.frames += 1
                if self._latest is not None:
                    if self._goal is None:
                        self.stats.without_goal += 1
                    else:
                        self.stats.dropped += 1
                self._latest = observation
            else:
                self._goal = observation
            self._lock.notify()

    # --- planning (worker thread) ---

    def _estimated(self, observation: Observation) -> Observation:
        if self.depth_backend is not None and observation.depth is None:
            observation.depth = self.depth_backend.estimate(observation.rgb[None])[0]
        return observation

    def _spin_for_frame(self) -> None:
        """Poll, holding no lock, until a frame and a goal are there or spin_s has passed (a running core stays at
        speed); the interpreter hands the GIL to the reader threads every switch interval meanwhile."""
        until = time.perf_counter() + self.spin_s
        while (self._latest is None or self._goal is None) and not self._stopping and time.perf_counter() < until:
            pass

    def _plan_loop(self) -> None:
        while True:
            if self.spin_s > 0:
                self._spin_for_frame()
            with self._lock:
                while (self._latest is None or self._goal is None) and not self._stopping:
                    self._lock.wait()
                if self._stopping:
                    return
                # zenoh does not order messages across keys, so a frame is steered by the goal set when planning starts
                observation, goal, self._latest = self._latest, self._goal, None
            try:
                picked = time.perf_counter()
                observation, goal = self._estimated(observation), self._estimated(goal)
                parts = {
                    "receive": observation.arrived - observation.received,
                    "queue": picked - observation.arrived,
                    "depth": time.perf_counter() - picked,
                }
                self._plan_and_publish(observation, goal, parts)
            except Exception as error:  # keep serving: the next frame may plan fine
                with self._lock:
                    self.stats.failed += 1
                    failed = self.stats.failed
                if failed <= 10 or failed % 100 == 0:
                    self.log(
                        f"planning failed for the frame stamped {observation.stamp_ns} ns ({failed} so far): "
                        f"{type(error).__name__}: {error}"
                    )

    def _plan_and_publish(self, observation: Observation, goal: Observation, parts: dict | None = None) -> None:
        """Plans, publishes and records; the plan's time_breakdown is where the frame's time went in the bridge
        (receive: parsing and decoding it, queue: waiting for the planner, depth, the planner's own parts, publish:
        sending and recording the plan), its planning_latency_s from its arrival to the plan going out."""
        plan = self.planner.plan(
            observation.rgb, goal.rgb, observation.depth, goal.depth, seed=self.seed, decode_frames=self.publish_frames
        )
        parts = dict(parts or {})
        parts["depth"] = parts.get("depth", 0.0) + plan.timings.get("depth", 0.0)
        for name in ("encode", "denoise", "vgar", "decode"):
            if plan.timings.get(name):
                parts[name] = plan.timings[name]
        publishing = time.perf_counter()
        with self._lock:
            self.stats.planned += 1
            number, dropped = self.stats.planned, self.stats.dropped
        message = plan_message(
            time.time_ns(),
            f"live/{number}",
            observation.stamp_ns,
            self.seed,
            plan.actions,
            plan.waypoints_units,
            plan.waypoints_m,
            self.planner.spacing,
            0.0,
            frames_dropped=dropped,
            goal_stamp_ns=goal.stamp_ns,
            time_breakdown=parts,
        )
        message.planning_latency_s = time.perf_counter() - observation.arrived
        if self._ros2_publishers is None:
            self._plan_publisher.put(message.SerializeToString())
        else:  # only ROS 2's messages: under the bridge, /swam/plan is the key swam/plan itself
            sent = self.ros2.publish(self._ros2_publishers, plan.waypoints_m, observation.stamp_ns)
            for topic, typename, payload in sent:
                self._record_ros2(topic, typename, payload)
        self._record(channels.PLAN, message)
        if self.publish_frames and plan.rgb is not None:
            for i, frame in enumerate(plan.rgb):
                stamp = observation.stamp_ns + (i + 1) * PLAN_STEP_PERIOD_NS
                image = compressed_image(stamp, channels.CAMERA_FRAME, encode_jpeg(frame), "jpeg")
                self._rgb_publisher.put(image.SerializeToString())
                self._record(channels.PLAN_RGB, image)
        with self._lock:
            self.stats.publish_s += time.perf_counter() - publishing

    def _record(self, channel: channels.Channel, message) -> None:
        if self.recorder is not None:
            with self._record_lock:
                self.recorder.write(channel, message, time.time_ns())

    def _record_ros2(self, ros_topic: str, typename: str, payload: bytes) -> None:
        """A ROS 2 message as it came or went, CDR with its ros2msg schema, on /ros2/<topic>."""
        if self.recorder is not None:
            topic, schema = self.ros2.recorded_topic(ros_topic), self.ros2.schema(typename)
            with self._record_lock:
                self.recorder.write_foreign(topic, schema, "cdr", payload, time.time_ns())

    def close(self) -> None:
        """Stop taking messages, let a plan in progress finish, and stop the worker."""
        for subscriber in self._subscribers:
            subscriber.undeclare()
        for reader in self._readers:
            reader.join()
        with self._lock:
            self._stopping = True
            self._lock.notify_all()
        self._worker.join()
        self._plan_publisher.undeclare()
        self._rgb_publisher.undeclare()
        for publisher in self._ros2_publishers or ():
            publisher.undeclare()


# --- replay: a recorded camera channel published as a live peer ---


@dataclass(frozen=True)
class ReplayOptions:
    speed: float | None = 1.0  # 1.0: the recorded rate; None: as fast as possible
    hz: float | None = None  # a fixed camera rate instead of the recorded one
    goal_ahead: int = 8  # without a recorded goal: the frame this many steps later is the goal of each frame
    goal_image: bytes | None = None  # a fixed goal (JPEG or PNG bytes) instead
    depth: bool = True  # publish /camera/depth (and goal depth) where the file has it
    loops: int = 1


def replay_messages(
    reader: ChannelReader, options: ReplayOptions, warn: Callable[[str], None] = lambda text: None
) -> Iterator[tuple[channels.Channel, Message, int]]:
    """(channel, message, log time) in publishing order, streamed: each frame's goal and depth go out before its image.

    A recording with a goal channel (a `swam live` recording) replays as it arrived; a decoded
    dataset gets the goal of frame k from frame k + goal_ahead of its episode, or the fixed goal image. An image the
    stages would refuse (messages.read_image: damaged, or a header claiming 60000x60000) is not published: its frame
    is skipped, with warn(why).
    """

    def acceptable(record) -> bool:
        try:
            read_image(record.message.data)
            return True
        except ImageError as error:
            warn(f"{reader.source} {record.channel.topic} at {record.log_time_ns} ns: {error}; frame skipped")
            return False

    topics = reader.topics()
    wanted = [
        c
        for c in INPUTS
        if c.topic in topics and (options.depth or c not in (channels.CAMERA_DEPTH, channels.GOAL_DEPTH))
    ]
    if channels.CAMERA_IMAGE not in wanted:
        raise PayloadError(
            f"no {channels.CAMERA_IMAGE.topic} channel to replay (the file has "
            f"{', '.join(sorted(topics)) or 'no channels'})"
        )
    if options.goal_image is not None or channels.GOAL_IMAGE.topic in topics:
        if options.goal_image is not None:
            wanted = [c for c in wanted if c not in (channels.GOAL_IMAGE, channels.GOAL_DEPTH)]
        first = True
        for record in reader.messages([c.topic for c in wanted]):
            if record.channel in (channels.CAMERA_IMAGE, channels.GOAL_IMAGE) and not acceptable(record):
                continue
            if first and options.goal_image is not None:
                goal = compressed_image(
                    from_timestamp(record.message.timestamp),
                    channels.CAMERA_FRAME,
                    options.goal_image,
                    image_format(options.goal_image) or "jpeg",
                )
                yield channels.GOAL_IMAGE, goal, record.log_time_ns
            first = False
            yield record.channel, record.message, record.log_time_ns
        return
    episodes = reader.episodes()
    if episodes:
        sequences = (by_topic for _, by_topic in reader.iter_episodes([c.topic for c in wanted], episodes))
    else:
        records = list(reader.messages([c.topic for c in wanted]))
        sequences = iter([{c.topic: [r for r in records if r.channel is c] for c in wanted}])
    for by_topic in sequences:
        images = by_topic[channels.CAMERA_IMAGE.topic]
        depth = {r.log_time_ns: r.message for r in by_topic.get(channels.CAMERA_DEPTH.topic, [])}
        poses = {r.log_time_ns: r.message for r in by_topic.get(channels.ROBOT_POSE.topic, [])}
        usable = [acceptable(record) for record in images]
        for k in range(len(images) - options.goal_ahead):
            image, goal = images[k], images[k + options.goal_ahead]
            if not (usable[k] and usable[k + options.goal_ahead]):
                continue
            if goal.log_time_ns in depth:
                goal_depth = channels.GOAL_DEPTH.message_type()
                goal_depth.CopyFrom(depth[goal.log_time_ns])
                yield channels.GOAL_DEPTH, goal_depth, image.log_time_ns
            goal_image = channels.GOAL_IMAGE.message_type()
            goal_image.CopyFrom(goal.message)
            yield channels.GOAL_IMAGE, goal_image, image.log_time_ns
            if image.log_time_ns in depth:
                yield channels.CAMERA_DEPTH, depth[image.log_time_ns], image.log_time_ns
            if image.log_time_ns in poses:
                yield channels.ROBOT_POSE, poses[image.log_time_ns], image.log_time_ns
            yield channels.CAMERA_IMAGE, image.message, image.log_time_ns
        # the path the robot drove after the last planned frame, so every plan can be scored from a recording
        for image in images[max(0, len(images) - options.goal_ahead) :]:
            if image.log_time_ns in poses:
                yield channels.ROBOT_POSE, poses[image.log_time_ns], image.log_time_ns


def replay(
    session: zenoh.Session,
    reader: ChannelReader,
    options: ReplayOptions,
    stop: threading.Event | None = None,
    on_frame: Callable[[int, float], None] | None = None,
    wait_for_subscriber_s: float = 10.0,
    warn: Callable[[str], None] = lambda text: None,
) -> int:
    """Publish the file's replay_messages at the recorded pace (or `hz`, or flat out); returns the camera frames sent.
    A frame the stages would refuse is skipped with warn(why).

    Waits up to `wait_for_subscriber_s` for a subscriber to the camera key, so the first frames
    are not published into the void. `on_frame(stamp_ns, perf_counter)` is called as each camera frame goes out.
    """
    stop = stop or threading.Event()
    # BLOCK rather than zenoh's default DROP: a replay delivers every recorded message; the bridge itself lets the
    # latest frame win
    publishers = {
        c.topic: session.declare_publisher(
            channels.zenoh_key(c),
            encoding=channels.zenoh_encoding(c),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        for c in INPUTS
    }
    camera = publishers[channels.CAMERA_IMAGE.topic]
    deadline = time.monotonic() + wait_for_subscriber_s
    while not camera.matching_status.matching and time.monotonic() < deadline and not stop.is_set():
        time.sleep(0.02)
    # the camera's subscriber is there; give its other subscriptions (goal, depth) a moment to arrive too
    deadline = min(deadline, time.monotonic() + OTHER_SUBSCRIBERS_GRACE_S)
    while (
        not all(p.matching_status.matching for p in publishers.values())
        and time.monotonic() < deadline
        and not stop.is_set()
    ):
        time.sleep(0.02)
    sent = 0
    try:
        for _ in range(options.loops):
            began, first_ns, frame_number = None, None, 0
            for channel, message, log_time_ns in replay_messages(reader, options, warn):
                if began is None:  # the clock starts with the first message, not while the file is opened
                    began, first_ns = time.perf_counter(), log_time_ns
                # a frame's goal and depth go out with it, at the frame's due time
                if options.hz:
                    due = began + frame_number / options.hz
                elif options.speed:
                    due = began + (log_time_ns - first_ns) / 1e9 / options.speed
                else:
                    due = 0.0
                delay = due - time.perf_counter()
                if stop.wait(max(delay, 0.0)) or stop.is_set():
                    return sent
                publishers[channel.topic].put(message.SerializeToString())
                if channel is channels.CAMERA_IMAGE:
                    frame_number += 1
                    sent += 1
                    if on_frame is not None:
                        on_frame(from_timestamp(message.timestamp), time.perf_counter())
    finally:
        for publisher in publishers.values():
            publisher.undeclare()
    return sent
