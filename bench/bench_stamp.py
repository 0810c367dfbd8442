"""What a checkpoint's stamp costs: hashing its weight files when it is written and when it is checked.

    python bench/bench_stamp.py [--gb 2] [--dir DIR]

Writes a weight file of --gb GB (random bytes: nothing to compress or skip) in a folder under DIR
(default: the system's temporary folder), then times `stamp_folder` (what every checkpoint write
does after its files are complete) and `folder_up_to_date` (what `swam train` does before deciding
that a checkpoint is current, and what a resume does), each twice: the first read may come from the
disk, the second from the page cache. It prints GB/s for each and the seconds the same rate gives for
the weight files of the paper-scale model (SWAM on CogVideoX-5b, 5,671 M parameters by
bench/bench_memory.py: 11.3 GB in bf16, 22.7 GB in float32), labelled as computed from the measured
rate.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stages.run_folder import folder_up_to_date, stamp_folder  # noqa: E402

# SWAM on CogVideoX-5b (bench/bench_memory.py): parameters, and bytes per parameter in each dtype.
PAPER_PARAMETERS = 5.671e9
PAPER_DTYPES = {"bf16": 2, "float32": 4}


def write_weights(path: pathlib.Path, gigabytes: float) -> int:
    size = int(gigabytes * 1e9)
    block = os.urandom(1 << 24)
    with path.open("wb") as handle:
        written = 0
        while written < size:
            chunk = block[: min(len(block), size - written)]
            handle.write(chunk)
            written += len(chunk)
    return size


def timed(function) -> float:
    began = time.perf_counter()
    function()
    return time.perf_counter() - began


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--gb", type=float, default=2.0, help="size of the weight file (GB)")
    parser.add_argument("--dir", type=pathlib.Path, help="where the folder goes (default: the temporary folder)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(dir=args.dir) as scratch:
        folder = pathlib.Path(scratch) / "ckpt"
        folder.mkdir()
        size = write_weights(folder / "diffusion_pytorch_model.safetensors", args.gb)
        rates = {}
        for name, step in (
            ("stamp (checkpoint write)", lambda: stamp_folder(folder, "bench", {}, "digest")),
            ("check (up to date, resume)", lambda: folder_up_to_date(folder, "digest")),
        ):
            seconds = [timed(step) for _ in range(2)]
            rates[name] = size / 1e9 / min(seconds)
            print(
                f"{name}: {size / 1e9:.1f} GB in {seconds[0]:.2f} s, then {seconds[1]:.2f} s: {rates[name]:.2f} GB/s"
            )
        assert folder_up_to_date(folder, "digest")
    slowest = min(rates.values())
    for dtype, width in PAPER_DTYPES.items():
        gigabytes = PAPER_PARAMETERS * width / 1e9
        print(
            f"computed from the slower rate: the 5B transformer in {dtype} ({gigabytes:.1f} GB) takes "
            f"{gigabytes / slowest:.0f} s to stamp or to check"
        )


if __name__ == "__main__":
    main()
