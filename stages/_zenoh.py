"""The zenoh options that `swam live` and `swam replay` share."""

from __future__ import annotations

import argparse
import pathlib

import zenoh

from swam_pipeline.live import DEFAULT_ENDPOINT, zenoh_config


def add_zenoh_arguments(parser: argparse.ArgumentParser, default_role: str) -> None:
    group = parser.add_argument_group(
        "zenoh", f"default: {default_role} {DEFAULT_ENDPOINT} only, multicast and gossip scouting off"
    )
    group.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)",
    )
    group.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint of a peer or router to dial (repeatable)",
    )
    group.add_argument(
        "--zenoh-config",
        type=pathlib.Path,
        metavar="FILE",
        help="a zenoh JSON5 configuration file (its scouting settings apply)",
    )


def open_session(args: argparse.Namespace, default_role: str) -> zenoh.Session:
    zenoh.init_log_from_env_or("error")
    listen, connect = args.listen, args.connect
    if not (listen or connect or args.zenoh_config):
        listen, connect = ([DEFAULT_ENDPOINT], []) if default_role == "listen on" else ([], [DEFAULT_ENDPOINT])
    return zenoh.open(zenoh_config(listen, connect, args.zenoh_config))
