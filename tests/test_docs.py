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
