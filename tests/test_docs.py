import json
import re

import pytest

from conftest import ROOT
from swam_pipeline import channels


def test_the_foxglove_page_lists_every_channel():
    page = (ROOT / "docs" / "foxglove.md").read_text()
    for topic, channel in channels.REGISTRY.items():
        assert f"`{topic}`" in page, f"docs/foxglove.md does not document {topic}"
        assert channel.schema_name in page


@pytest.mark.parametrize("name", ["swam_plan_layout.json", "swam_navigate_layout.json"])
def test_foxglove_layout_names_only_registered_topics(name):
    layout = json.loads((ROOT / "foxglove" / name).read_text())
    text = json.dumps(layout["configById"])
    topics = set(re.findall(r'"(/[a-z_/]+)', text)) | {
        p.split(".")[0] for p in re.findall(r'"(/[a-z_/]+\.[a-z_]+)"', text)
    }
    assert topics and all(t.split(".")[0] in channels.REGISTRY for t in topics), topics
    leaves = []

    def walk(node):
        if isinstance(node, str):
            leaves.append(node)
        else:
            walk(node["first"])
            walk(node["second"])

    walk(layout["layout"])
    assert sorted(leaves) == sorted(layout["configById"])


def test_the_readme_is_a_front_door_and_every_link_resolves():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", page.read_text()):
            assert (page.parent / target).exists(), f"{page.name} links to {target}, which does not exist"


def _docs_check():
    import importlib.util

    spec = importlib.util.spec_from_file_location("docs_check", ROOT / "scripts" / "docs_check.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_docs_check_finds_wrong_commands_and_figures():
    check = _docs_check()
    assert check.check_swam("swam navigate --run-dir RUN --bands 4,8") == []
    assert "has no option --nope" in check.check_swam("swam navigate --run-dir RUN --nope 3")[0]
    assert "--bands '0' is refused" in check.check_swam("swam navigate --bands 0")[0]
    assert "is not one of" in check.check_swam("swam sim --clock fast")[0]
    assert "no stage 'nosuch'" in check.check_swam("swam nosuch --x")[0]
    assert check.check_make("make pipeline DATA=recon") == [] and check.check_make("make ablation-swam_depth") == []
    assert "no target 'nosuch'" in check.check_make("make nosuch")[0]
    assert "no variable NOPE" in check.check_make("make pipeline NOPE=1")[0]
    lines = check.command_lines(
        "```sh\nmake setup && swam live --ckpt X \\\n  --seed 3   # comment\n```\nsee `swam sim`"
    )
    assert lines == ["make setup", "swam live --ckpt X  --seed 3   # comment", "swam sim"]
    readme = (
        "| **SWAM** | **1.19 ± 0.06** | 8 % | 0.24 | 0.20 s | — |\n"
        "| GNM | 1.22 ± 0.05 | -3 % | 0.25 | 0.005 s | tie |\n"
        "| oracle: true goal pose | 0.10 | 100 % | 0.98 | — | — |"
    )
    scores = {
        "methods": {
            "swam": {
                "ate": 1.1921,
                "ate_std": 0.0623,
                "success@1.0": 0.2389,
                "time_s": 0.1972,
                "headroom_share": 0.08,
            },
            "gnm": {
                "ate": 1.2161,
                "ate_std": 0.0544,
                "success@1.0": 0.2533,
                "time_s": 0.0048,
                "vs_swam": "tie",
                "headroom_share": -0.031,
            },
            "oracle_goal_pose": {"ate": 0.1, "success@1.0": 0.98, "time_s": 0.0, "headroom_share": 1.0},
        }
    }
    assert check.check_headline(readme, scores) == []
    scores["methods"]["gnm"]["ate"] = 1.23
    scores["methods"]["swam"]["headroom_share"] = 0.2
    assert check.check_headline(readme, scores) == [
        "README headline: SWAM share of the headroom 8 %, docs/results/scores.json has 0.2",
        "README headline: GNM ATE 1.22, docs/results/scores.json has 1.2300",
    ]


def test_the_docs_agree_with_the_code_and_the_committed_results():
    assert _docs_check().check() == []


def test_the_library_never_imports_the_stage_layer():
    import ast

    for path in sorted((ROOT / "swam_pipeline").rglob("*.py")):
        if "proto" in path.parts:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [alias.name for alias in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            assert not any(name == "stages" or name.startswith("stages.") for name in names), path
