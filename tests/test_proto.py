import subprocess
import sys

from conftest import ROOT


def test_generated_code_is_current(tmp_path):
    """The committed swam_pipeline/proto/swam/*_pb2.py match what `make proto` generates from schemas/."""
    subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "gen_proto.py"), "--out", str(tmp_path)],
        check=True,
        capture_output=True,
    )
    committed = ROOT / "swam_pipeline" / "proto" / "swam"
    generated = sorted(p.name for p in (tmp_path / "swam").iterdir())
    assert generated == sorted(p.name for p in committed.iterdir() if p.is_file() and not p.name.endswith(".pyc"))
    for name in generated:
        assert (tmp_path / "swam" / name).read_text() == (committed / name).read_text(), (
            f"{name} is stale: run `make proto`"
        )
