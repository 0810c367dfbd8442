"""The `swam` command itself: listing the stages is cheap, each stage's own help is complete."""

import subprocess
import sys

from stages.cli import STAGES

LIST_STAGES = """
import sys
from stages.cli import main
try:
    main(["--help"])
except SystemExit:
    pass
print(sorted(name for name in ("torch", "diffusers", "mcap", "stages.train") if name in sys.modules))
"""


def test_swam_help_lists_every_stage_without_importing_any():
    result = subprocess.run([sys.executable, "-c", LIST_STAGES], capture_output=True, text=True, check=True)
    assert result.stdout.strip().splitlines()[-1] == "[]"
    listed = " ".join(result.stdout.split())  # argparse wraps the help lines
    for name, (_, help_text) in STAGES.items():
        assert f"{name} {' '.join(help_text.split()[:4])}" in listed


def test_a_stage_help_shows_its_own_arguments(capsys):
    from stages.cli import main

    try:
        main(["train", "--help"])
    except SystemExit as exit_:
        assert exit_.code == 0
    out = capsys.readouterr().out
    assert "--frame-prior" in out and "--run-dir" in out


def test_an_unknown_method_is_one_line_naming_it(tmp_path, capsys):
    from stages.cli import main

    for stage in ("baselines", "navigate"):
        extra = ["--data-dir", str(tmp_path)] if stage == "navigate" else []
        assert main([stage, "--run-dir", str(tmp_path), "--methods", "gnm,teleport", *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "teleport" in err[0] and "choose from" in err[0], err
