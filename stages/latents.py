"""swam latents: 01_decoded.mcap + 02_depth.mcap + the VAE -> 03_latents.mcap.

Channels: /latents/frame (every frame's RGB and depth latents, each frame encoded alone) and
/latents/segment (every training segment and evaluation query: normalised actions, the goal
position in the start frame, and with a 4x temporal VAE the clip latents).
"""

from __future__ import annotations

import argparse
import pathlib

from tqdm import tqdm

from stages.arguments import add_device_argument, goal_steps_argument, positive_int
from stages.progress import Warnings, report
from stages.run_folder import DECODED, DEPTH, LATENTS, VAE, read_run_file, record_provenance
from stages.shards import Shard, ShardedOutput, add_shard_argument
from swam_pipeline import channels
from swam_pipeline.datasets.actions import GOAL_STEPS, HORIZON
from swam_pipeline.frames import read_episode_frames
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.latents import encode_frames, rescaled_goal_actions, segment_actions
from swam_pipeline.mcap_io import ChannelWriter, to_timestamp
from swam_pipeline.model.latent_store import open_latent_store
from swam_pipeline.messages import vectors
from swam_pipeline.proto.swam.action_pb2 import ActionSequence, Vector2
from swam_pipeline.errors import InputError
from swam_pipeline.proto.swam.episode_pb2 import Segment
from swam_pipeline.proto.swam.latents_pb2 import LatentFrame, LatentSegment, RescaledGoal
from swam_pipeline.tensors import to_tensor
from swam_pipeline.vae import encode, load_vae, temporal_compression

NAME = "latents"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--run-dir", type=pathlib.Path, required=True, help="run folder holding 01_decoded.mcap and 02_depth.mcap"
    )
    parser.add_argument(
        "--vae",
        type=pathlib.Path,
        help="VAE folder (diffusers layout; a CogVideoX folder with vae/ works too); default: <run-dir>/vae from "
        "fit-vae",
    )
    parser.add_argument("--batch-size", type=positive_int, default=64)
    parser.add_argument(
        "--segment-lengths",
        default="9",
        help="training segment lengths in frames, e.g. 9,17,33,65 for variable-length training "
        "(the decoded 9-frame segments and queries are always kept; longer ones are cut from the training episodes at "
        "a stride of half their length)",
    )
    parser.add_argument(
        "--goal-steps",
        type=goal_steps_argument,
        default=GOAL_STEPS,
        help="each training segment's extra goals for the condition loss, comma-separated frames ahead (the path to "
        f"each at 8 steps), or none (default: {','.join(map(str, GOAL_STEPS))})",
    )
    parser.add_argument(
        "--dtype",
        choices=["float16", "float32"],
        default="float32",
        help="storage type of the latents (float16 halves the file; the Planner then differs by its rounding)",
    )
    add_device_argument(parser)
    add_shard_argument(parser)
    parser.add_argument("--force", action="store_true")


def run(args: argparse.Namespace) -> int:
    decoded_path, depth_path = args.run_dir / DECODED, args.run_dir / DEPTH
    vae_dir = args.vae or args.run_dir / VAE
    shard = Shard.parse(args.shard)
    lengths = _segment_lengths(args.segment_lengths)
    config = {
        "vae": str(vae_dir.resolve()),
        "dtype": args.dtype,
        "segment_lengths": lengths,
        "goal_steps": list(args.goal_steps),
    }
    out = ShardedOutput(shard, args.run_dir / LATENTS, NAME, config, [decoded_path, depth_path, vae_dir])
    if not args.force and out.whole_up_to_date():
        report(NAME, f"{out.final} is up to date")
    else:
        if args.force or not out.part_up_to_date():
            _encode(args, shard, out, vae_dir, lengths)
        out.finish(read_run_file(decoded_path).episodes() if shard.merges else None)
    if shard.is_main and (shard.count == 1 or shard.merges):
        # the store training and planning read it through: built once, here, rather than by the first reader
        open_latent_store(read_run_file(out.final), lambda text: report(NAME, text), check=False)
    return 0


def _encode(args, shard: Shard, out: ShardedOutput, vae_dir, lengths: list[int]) -> None:
    decoded_path, depth_path = args.run_dir / DECODED, args.run_dir / DEPTH
    output, config, digest = out.path, out.config, out.digest
    vae = load_vae(vae_dir).to(shard.device(args.device))
    size = (int(vae.config.sample_height), int(vae.config.sample_width))
    ratio = temporal_compression(vae)

    decoded, depth = read_run_file(decoded_path), read_run_file(depth_path)
    depth_info = depth.metadata("swam.depth") or {}
    owned = [e for e in decoded.episodes() if shard.owns(e.index)]
    warnings = Warnings(NAME)
    counts = {"frames": 0, "segments": 0}
    latent_shape = None
    with (
        tqdm(total=sum(e.num_frames - len(e.skipped_frames) for e in owned), desc="latents", unit="frame") as bar,
        ChannelWriter(output) as writer,
    ):
        record_provenance(writer, NAME, config, digest)
        writer.add_metadata(
            "swam.latents",
            {
                "vae": str(vae_dir.resolve()),
                "scaling_factor": str(vae.config.scaling_factor),
                "temporal_compression_ratio": str(ratio),
                "latent_channels": str(vae.config.latent_channels),
                "sample_size": f"{size[1]}x{size[0]}",
                "dtype": args.dtype,
                "depth_backend": depth_info.get("backend", ""),
                "depth_weights": depth_info.get("weights", ""),
            },
        )
        for frames, episode_segments in read_episode_frames(decoded, depth, owned, with_segments=True):
            episode = frames.episode
            rgb, depth_maps = fit_to_size(frames.rgb, size), fit_to_size(frames.depth, size)
            rgb_latents = encode_frames(vae, rgb, args.batch_size)
            depth_latents = encode_frames(vae, depth_maps, args.batch_size)
            for row, time_ns in enumerate(frames.times_ns):
                writer.write(
                    channels.LATENT_FRAME,
                    LatentFrame(
                        timestamp=to_timestamp(int(time_ns)),
                        episode=episode.name,
                        index=int(frames.indices[row]),
                        rgb=to_tensor(rgb_latents[row], "rgb", args.dtype),
                        depth=to_tensor(depth_latents[row], "depth", args.dtype),
                    ),
                    int(time_ns),
                )
            counts["frames"] += len(frames.times_ns)
            latent_shape = tuple(rgb_latents.shape[1:])
            for segment in episode_segments + _longer_segments(episode, frames, lengths):
                horizon = segment.goal_index - segment.start_index
                try:
                    rows = [frames.index_of(segment.start_index + i) for i in range(horizon + 1)]
                except KeyError as missing:
                    warnings.warn(
                        f"{decoded_path} segment {segment.id}: frame {missing} has no usable image or depth; segment "
                        f"skipped"
                    )
                    continue
                actions, goal = segment_actions(frames, segment.start_index, episode.metric_waypoint_spacing, horizon)
                time_ns = int(frames.times_ns[rows[0]])
                message = LatentSegment(
                    timestamp=to_timestamp(time_ns),
                    segment=segment,
                    goal_position=Vector2(x=float(goal[0]), y=float(goal[1])),
                    actions=ActionSequence(
                        timestamp=to_timestamp(time_ns),
                        id=segment.id,
                        units=ActionSequence.NORMALIZED,
                        deltas=vectors(actions),
                        metric_waypoint_spacing=episode.metric_waypoint_spacing,
                    ),
                    frame_stamps=[to_timestamp(int(frames.times_ns[r])) for r in rows],
                    rescaled_goals=_rescaled_goals(frames, segment, args.goal_steps, horizon)
                    if segment.kind == Segment.TRAIN and horizon == HORIZON
                    else [],
                )
                if ratio != 1:
                    message.rgb_clip.CopyFrom(to_tensor(encode(vae, rgb[rows][None])[0], "rgb_clip", args.dtype))
                    message.depth_clip.CopyFrom(
                        to_tensor(encode(vae, depth_maps[rows][None])[0], "depth_clip", args.dtype)
                    )
                writer.write(channels.LATENT_SEGMENT, message, time_ns)
                counts["segments"] += 1
            bar.update(len(frames.times_ns))
    report(
        NAME,
        f"wrote {output}: {counts['frames']} frame latents, {counts['segments']} segments and queries "
        f"(latents {'x'.join(map(str, latent_shape or ()))} per frame, {ratio}x temporal VAE); {warnings.summary()}",
    )


def _rescaled_goals(frames, segment, goal_steps: tuple[int, ...], horizon: int) -> list[RescaledGoal]:
    spacing = frames.episode.metric_waypoint_spacing
    start = to_timestamp(int(frames.times_ns[frames.index_of(segment.start_index)]))
    goals = rescaled_goal_actions(frames, segment.start_index, spacing, tuple(s for s in goal_steps if s != horizon))
    return [
        RescaledGoal(
            steps=steps,
            goal_stamp=to_timestamp(int(frames.times_ns[frames.index_of(segment.start_index + steps)])),
            actions=ActionSequence(
                timestamp=start,
                id=f"{segment.id}@{steps}",
                units=ActionSequence.NORMALIZED,
                deltas=vectors(actions),
                metric_waypoint_spacing=spacing,
            ),
        )
        for steps, actions in goals.items()
    ]


def _segment_lengths(text: str) -> list[int]:
    try:
        lengths = sorted({int(v) for v in text.split(",")})
    except ValueError:
        lengths = []
    if not lengths or lengths[0] != HORIZON + 1 or any(length % 8 != 1 for length in lengths):
        raise InputError(
            f"--segment-lengths {text}",
            f"expected lengths of 8k + 1 frames starting with {HORIZON + 1}, e.g. 9,17,33,65",
        )
    return lengths


def _longer_segments(episode, frames, lengths: list[int]) -> list[Segment]:
    """Training segments longer than 9 frames, for variable-length training."""
    if episode.split != "train":
        return []
    present = set(frames.indices.tolist())
    segments = []
    for length in lengths[1:]:
        for start in range(0, episode.num_frames - length + 1, (length - 1) // 2):
            if all(i in present for i in range(start, start + length)):
                segments.append(
                    Segment(
                        timestamp=to_timestamp(int(frames.times_ns[frames.index_of(start)])),
                        id=f"{episode.name}/{start}+{length}",
                        kind=Segment.TRAIN,
                        episode=episode.name,
                        start_index=start,
                        goal_index=start + length - 1,
                        split="train",
                    )
                )
    return segments
