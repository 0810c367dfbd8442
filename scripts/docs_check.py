"""Check the docs against the code and the measured results (`make docs-check`, run by `make test`).

    python scripts/docs_check.py                       # check README.md and docs/*.md
    python scripts/docs_check.py --snapshot runs/synthetic   # copy a run's summaries to docs/results/ first

Checks:
- every `swam ...` and `make ...` line in a code block of README.md and docs/*.md: the stage or
  target exists, every --flag exists for that stage and every value that is not a placeholder
  (RUN, DIR, <run>, ...) is one the flag accepts; every VAR= of a make line is a Makefile variable;
- every relative link resolves;
- the README's headline table equals docs/results/scores.json (the committed summary of the run
  it quotes) to the digits it prints, and its closed-loop sentence equals docs/results/navigate.json;
- the study's table in the README is the one docs/results/study's committed rows make (scripts/study_rows.py).
Exits 1 with one line per problem.
"""

from __future__ import annotations

import argparse
import functools
import json
import pathlib
import re
import shlex
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
# README's display names -> scores.json's methods
HEADLINE_NAMES = {
    "NoMaD": "nomad",
    "SWAM": "swam",
    "GNM": "gnm",
    "NWM+NoMaD x16": "nwm_nomad_x16",
    "NWM's CEM planner": "nwm_cem",
    "mean path": "mean_path",
    "oracle: true goal pose": "oracle_goal_pose",
    "oracle: true distance": "oracle_distance",
}
CLOSED_LOOP_NAMES = {
    "NoMaD": "nomad",
    "SWAM": "swam",
    "mean path": "mean_path",
    "GNM": "gnm",
    "the route oracle": "oracle",
}
PLACEHOLDER = re.compile(r"^([A-Z][A-Z0-9_/]*|.*[<>].*|.*\.\.\..*|\$.*)$")


def pages() -> list[pathlib.Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def command_lines(text: str) -> list[str]:
    """The `swam ...` and `make ...` lines of a page's fenced code blocks, continuations joined, comments cut."""
    lines, inside, pending = [], False, ""
    for raw in text.splitlines():
        if raw.lstrip().startswith("```"):
            inside, pending = not inside, ""
            continue
        if not inside:
            continue
        line = pending + raw.strip()
        if line.endswith("\\"):
            pending = line[:-1] + " "
            continue
        pending = ""
        for part in re.split(r"\s*(?:&&|;|&(?!&))\s*", line):
            if re.match(r"^(swam|make)\b", part):
                lines.append(part)
    # inline spans that are whole commands (a synopsis with [optional] parts, ... or alternatives is not)
    for span in re.findall(r"`((?:swam|make) [^`]*)`", text):
        for part in re.split(r"\s*(?:&&|;)\s*", span):
            if re.match(r"^(swam|make) ", part) and not re.search(r"[\[|]|\.\.\.", part):
                lines.append(part)
    return lines


def _tokens(line: str) -> list[str]:
    return shlex.split(line, comments=True)


@functools.cache
def stage_options(stage: str) -> dict:
    """--flag -> argparse action of one stage (each stage's parser is built once)."""
    from stages.cli import build_parser

    parser = build_parser(stage)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[stage]
    return sub._option_string_actions


def check_swam(line: str) -> list[str]:
    from stages.cli import STAGES

    tokens = _tokens(line)[1:]
    if not tokens or tokens[0] in ("-h", "--help"):
        return []
    stage = tokens[0]
    if stage == "chain" or PLACEHOLDER.match(stage):
        return []
    if stage not in STAGES:
        return [f"`{line}`: no stage {stage!r}"]
    options = stage_options(stage)
    problems, index = [], 1
    while index < len(tokens):
        token = tokens[index]
        index += 1
        if not token.startswith("--"):
            continue
        flag, _, inline = token.partition("=")
        action = options.get(flag)
        if action is None:
            problems.append(f"`{line}`: swam {stage} has no option {flag}")
            continue
        if action.nargs == 0:
            continue
        value = inline if inline else (tokens[index] if index < len(tokens) else None)
        if not inline:
            index += 1
        if value is None or PLACEHOLDER.match(value):
            continue
        try:
            # A value that depends on the machine (a CUDA device) is held to its form only.
            check = getattr(action.type, "documented", action.type)
            converted = check(value) if callable(check) else value
        except (argparse.ArgumentTypeError, ValueError, TypeError) as error:
            problems.append(f"`{line}`: {flag} {value!r} is refused ({error})")
            continue
        if action.choices is not None and converted not in action.choices:
            problems.append(f"`{line}`: {flag} {value!r} is not one of {', '.join(map(str, action.choices))}")
    return problems


@functools.cache
def makefile_names() -> tuple[set[str], list[str], set[str]]:
    """(targets, pattern targets, variables) of the Makefile."""
    text = (ROOT / "Makefile").read_text()
    targets, patterns = set(), []
    for match in re.finditer(r"^([A-Za-z0-9_%.\-]+)\s*:(?!=)", text, re.M):
        name = match.group(1)
        if "%" in name:
            patterns.append(name)
        else:
            targets.add(name)
    variables = set(re.findall(r"^([A-Z][A-Z0-9_]*)\s*[:?+]?=", text, re.M)) | set(
        re.findall(r"\$\(([A-Z][A-Z0-9_]*)\)", text)
    )
    return targets, patterns, variables


def check_make(line: str) -> list[str]:
    targets, patterns, variables = makefile_names()
    problems = []
    for token in _tokens(line)[1:]:
        if token.startswith("-") or ("=" not in token and PLACEHOLDER.match(token)):
            continue
        name, equals, _ = token.partition("=")
        if equals:
            if name not in variables:
                problems.append(f"`{line}`: the Makefile has no variable {name}")
        elif token not in targets and not any(re.fullmatch(p.replace("%", ".+"), token) for p in patterns):
            problems.append(f"`{line}`: the Makefile has no target {token!r}")
    return problems


def check_links(page: pathlib.Path) -> list[str]:
    return [
        f"{page.relative_to(ROOT)} links to {target}, which does not exist"
        for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", page.read_text())
        if not (page.parent / target).exists()
    ]


def _close(printed: str, value: float) -> bool:
    """Whether `value` prints as `printed` to the digits shown (half a unit of the last digit)."""
    decimals = len(printed.partition(".")[2])
    return abs(float(printed) - value) <= 0.5 * 10**-decimals + 1e-9


def check_headline(readme: str, scores: dict) -> list[str]:
    """README's headline rows (method | ATE ± std | share of the headroom | success@1.0 | time | SWAM is) against
    scores.json."""
    problems, seen = [], 0
    row = re.compile(
        r"^\| \**([^|*]+?)\** \| \**([\d.]+)(?: ± ([\d.]+))?\** \| (—|-?\d+ %) \| ([\d.]+) \| (?:([\d.]+) s|—) \| "
        r"([^|]+) \|$"
    )
    for line in readme.splitlines():
        match = row.match(line.strip())
        if not match or match.group(1) not in HEADLINE_NAMES:
            continue
        seen += 1
        name, ate, std, share, success, time_s, verdict = match.groups()
        method = scores["methods"].get(HEADLINE_NAMES[name])
        if method is None:
            problems.append(f"README headline: {name} is not in docs/results/scores.json")
            continue
        checks = [("ATE", ate, method["ate"]), ("success@1.0", success, method["success@1.0"])]
        checks += [("ATE std", std, method.get("ate_std") or 0.0)] if std else []
        checks += [("time", time_s, method["time_s"])] if time_s else []
        for what, printed, value in checks:
            if not _close(printed, value):
                problems.append(f"README headline: {name} {what} {printed}, docs/results/scores.json has {value:.4f}")
        recorded = method.get("headroom_share")
        if (share == "—") != (recorded is None) or (recorded is not None and not _close(share[:-2], 100 * recorded)):
            problems.append(
                f"README headline: {name} share of the headroom {share}, docs/results/scores.json has {recorded}"
            )
        expected = method.get("vs_swam") or "—"
        if verdict.strip() != expected:
            problems.append(f"README headline: {name} 'SWAM is' {verdict.strip()!r}, scores.json says {expected!r}")
        problems += _unbacked_verdict(name, verdict.strip(), method.get("vs_swam_interval"))
    if seen == 0:
        problems.append("README: no headline table rows found")
    return problems


def _unbacked_verdict(name: str, verdict: str, interval: dict | None) -> list[str]:
    """A better or worse with no paired interval that excludes zero on its side (other's ATE - SWAM's)."""
    if verdict not in ("better", "worse"):
        return []
    low, high = (interval or {}).get("interval") or (0.0, 0.0)
    if (verdict == "better" and low > 0) or (verdict == "worse" and high < 0):
        return []
    return [f"README headline: {name} 'SWAM is {verdict}' without a paired 95 % interval on that side of zero"]


# Comparative claims in prose; a line that makes one must carry its paired interval.
CLAIM = re.compile(r"\b(beats?|better than|worse than|outperforms?)\b", re.IGNORECASE)


def check_claims(readme: str) -> list[str]:
    """README lines claiming one method beats another without a paired 95 % interval on the line."""
    return [
        f"README: a claim without its paired 95 % interval: {line.strip()[:100]!r}"
        for line in readme.splitlines()
        if CLAIM.search(line) and "95 %" not in line and not line.lstrip().startswith("|")
    ]


def check_closed_loop(readme: str, navigate: dict) -> list[str]:
    """README's closed-loop sentence ("success NoMaD 0.51, SWAM 0.34, ...") against navigate.json."""
    match = re.search(r"success ((?:[A-Za-z' +]+ \d\.\d\d,? ?)+)", readme.replace("\n", " "))
    if not match:
        return []
    problems = []
    for name, printed in re.findall(r"([A-Za-z' +]+?) (\d\.\d\d)", match.group(1)):
        name = name.strip(" ,").removeprefix("and ").strip()
        method = CLOSED_LOOP_NAMES.get(name)
        if method is None:
            continue
        value = navigate["methods"].get(method, {}).get("all", {}).get("success", {}).get("mean")
        if value is None or not _close(printed, value):
            problems.append(f"README closed loop: {name} success {printed}, docs/results/navigate.json has {value}")
    return problems


def check_study_headline(readme: str) -> list[str]:
    """The lines between the README's study markers against the table the committed study rows make (none while no
    training run has finished)."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import study_rows

    if study_rows.STUDY_BEGIN not in readme:
        return []
    written = readme.split(study_rows.STUDY_BEGIN, 1)[1].partition(study_rows.STUDY_END)[0].strip("\n")
    folder = RESULTS / "study"
    expected = "\n".join(study_rows.headline(study_rows.load_runs(folder))) if any(folder.glob("run*.json")) else ""
    if written != expected:
        return ["README: the study's table is not the one docs/results/study's rows make (make study-report)"]
    return []


def snapshot(run_dir: pathlib.Path) -> None:
    """The run's summaries as docs/results/{scores,navigate}.json: the per-query results compact (every method,
    training run and sampling seed: ATE, RPE, final distance; swam_pipeline.comparison.compact_per_query), without
    the predicted paths and the per-episode lists."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    scores = json.loads((run_dir / "scores.json").read_text())
    kept = {
        key: scores[key]
        for key in ("format", "methods", "frame_floors", "run", "diagnostics", "val", "zero_shot")
        if key in scores
    }
    from swam_pipeline.comparison import compact_per_query

    kept["per_query"] = compact_per_query(scores["per_query"])
    (RESULTS / "scores.json").write_text(json.dumps(kept, indent=1) + "\n")
    if (run_dir / "navigate.json").is_file():
        navigate = json.loads((run_dir / "navigate.json").read_text())
        kept = {key: navigate[key] for key in ("format", "split", "metric_waypoint_spacing", "config", "methods")}
        (RESULTS / "navigate.json").write_text(json.dumps(kept, indent=1) + "\n")


def check() -> list[str]:
    problems = []
    for page in pages():
        text = page.read_text()
        for line in command_lines(text):
            found = check_swam(line) if line.startswith("swam") else check_make(line)
            problems += [f"{page.relative_to(ROOT)}: {p}" for p in found]
        problems += check_links(page)
    readme = (ROOT / "README.md").read_text()
    if "docs/results/scores.json" not in readme:
        problems.append("README: the headline table does not cite docs/results/scores.json")
    problems += check_claims(readme)
    if (RESULTS / "scores.json").is_file():
        problems += check_headline(readme, json.loads((RESULTS / "scores.json").read_text()))
    else:
        problems.append("docs/results/scores.json is missing (python scripts/docs_check.py --snapshot RUN_DIR)")
    if (RESULTS / "navigate.json").is_file():
        problems += check_closed_loop(readme, json.loads((RESULTS / "navigate.json").read_text()))
    problems += check_study_headline(readme)
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--snapshot", type=pathlib.Path, metavar="RUN_DIR", help="copy the run's summaries first")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    if args.snapshot:
        snapshot(args.snapshot)
    problems = check()
    for problem in problems:
        print(f"docs-check: {problem}", file=sys.stderr)
    if not problems:
        print(f"docs-check: {len(pages())} pages, commands, links and the headline figures agree")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
