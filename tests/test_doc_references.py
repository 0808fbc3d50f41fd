"""References between the docs, the comments and the code that must not go stale.

A comment or a doc that names a section of the README or of ``docs/*.md`` (``README, "X"``,
``docs/task.md, "The learner"``, ``[usage.md](usage.md), "Resuming a run"``, a link to
``task.md#6-the-learner``) names one that exists; the docs' lists of built-in names (the registry
table of docs/extending.md, the strategies of docs/usage.md, the networks of the README's layout)
list what is registered.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from uav_tl.agent import AGENTS, NETWORKS
from uav_tl.cities.catalog import CITY_SOURCES, MAP_SOURCES
from uav_tl.radio import CHANNELS, PRIORS
from uav_tl.training import LOGGERS
from uav_tl.transfer import STRATEGIES

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

# a document, then its section's title in double quotes or between asterisks, on the same line or
# the next (a comment wrapped after the document: "README,\n# *Section*")
SECTION_REF = re.compile(
    r"""(?P<doc>\bREADME(?:\.md)?|(?:docs/)?[\w-]+\.md)(?:\)?,[ \t]*|\)?[ \t]+)"""
    r"""(?:\n[ \t]*(?:\#|//)?[ \t]*)?(?P<q>["*])(?P<title>[^"*\n]{2,80})(?P=q)"""
)
ANCHOR_LINK = re.compile(r"\]\((?P<doc>(?:[\w./-]+\.md)?)#(?P<anchor>[\w-]+)\)")


def sources() -> list[Path]:
    """The files whose comments and text are checked: the package, the configs, the docs, the README,
    the benchmarks and the tests."""
    return sorted(
        [
            *(ROOT / "uav_tl").rglob("*.py"),
            *(ROOT / "conf").rglob("*.yaml"),
            *DOCS.glob("*.md"),
            ROOT / "README.md",
            *(ROOT / "benchmarks").glob("*.py"),
            *(p for p in (ROOT / "tests").glob("*.py") if p.name != Path(__file__).name),  # not its examples
        ]
    )


def sections(md: Path) -> list[str]:
    """The titles of a Markdown file's sections: its headings (also without a leading "6." number),
    and the bold lead of a paragraph (``**Real geometry** (...)``), which the long pages use as one."""
    out = []
    for line in md.read_text().splitlines():
        m = re.match(r"#+\s+(.*?)\s*$", line) or re.match(r"(?:>\s*)?\*\*(.+?)\.?\*\*", line)
        if m:
            out += [m.group(1), re.sub(r"^\d+(\.\d+)*\.?\s+", "", m.group(1))]
    return out


def names_a_section(md: Path, title: str) -> bool:
    """``title`` is a section of ``md``, or the start of one's title ("On a cluster" for "On a
    cluster (Slurm)")."""
    return any(s == title or (s.startswith(title) and s[len(title)] in " :(,") for s in sections(md))


def slug(heading: str) -> str:
    """The anchor GitHub gives a heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def target(doc: str, where: Path) -> Path:
    if doc.startswith("README"):
        return ROOT / "README.md"
    return where.parent / doc if where.suffix == ".md" and "/" in doc else DOCS / Path(doc).name


def line_of(text: str, pos: int) -> int:
    return text[:pos].count("\n") + 1


def test_named_sections_exist():
    stale = []
    for f in sources():
        text = f.read_text()
        for m in SECTION_REF.finditer(text):
            md = target(m.group("doc"), f)
            if not md.is_file() or not names_a_section(md, m.group("title")):
                stale.append(f"{f.relative_to(ROOT)}:{line_of(text, m.start())}: {m.group(0)!r}")
    assert not stale, "these name a section that does not exist:\n" + "\n".join(stale)


def test_section_links_exist():
    stale = []
    for f in [ROOT / "README.md", *DOCS.glob("*.md")]:
        text = f.read_text()
        for m in ANCHOR_LINK.finditer(text):
            md = (f.parent / m.group("doc")).resolve() if m.group("doc") else f
            anchors = {slug(line.lstrip("#")) for line in md.read_text().splitlines() if line.startswith("#")}
            if m.group("anchor") not in anchors:
                stale.append(f"{f.relative_to(ROOT)}:{line_of(text, m.start())}: {m.group(0)!r}")
    assert not stale, "these link to a section that does not exist:\n" + "\n".join(stale)


def test_the_checks_find_a_stale_reference(tmp_path):
    """The patterns catch what they are for (so the two tests above cannot pass by matching nothing)."""
    text = '# README, "Status and limits"\n# docs/usage.md, "Resuming a run"\n# (README,\n# *The task*)\n'
    found = [(m.group("doc"), m.group("title")) for m in SECTION_REF.finditer(text)]
    assert found == [("README", "Status and limits"), ("docs/usage.md", "Resuming a run"), ("README", "The task")]
    assert not names_a_section(ROOT / "README.md", "Status and limits")
    assert names_a_section(DOCS / "usage.md", "Resuming a run") and names_a_section(DOCS / "task.md", "The learner")
    assert slug("2. The objective: steps plus outage") == "2-the-objective-steps-plus-outage"
    assert sum(len(SECTION_REF.findall(f.read_text())) for f in sources()) >= 20  # what the tests above check
    assert sum(len(ANCHOR_LINK.findall(f.read_text())) for f in DOCS.glob("*.md")) >= 5


REGISTRIES = {
    "AGENTS": AGENTS,
    "NETWORKS": NETWORKS,
    "STRATEGIES": STRATEGIES,
    "CITY_SOURCES": CITY_SOURCES,
    "MAP_SOURCES": MAP_SOURCES,
    "CHANNELS": CHANNELS,
    "PRIORS": PRIORS,
    "LOGGERS": LOGGERS,
}


@pytest.mark.parametrize("name", sorted(REGISTRIES))
def test_the_registry_table_lists_what_is_registered(name):
    rows = [line for line in (DOCS / "extending.md").read_text().splitlines() if line.startswith("| `")]
    (row,) = [r for r in rows if f".{name}`" in r]
    built_in = re.findall(r"`(\w+)`", row.rstrip(" |").rsplit("|", 1)[-1])
    assert built_in == list(REGISTRIES[name].names()), row


def test_the_usage_page_and_the_readme_list_every_strategy_and_network():
    usage = " ".join((DOCS / "usage.md").read_text().split())
    (listed,) = re.findall(r"`strategy/` \(([^)]*)\)", usage)
    assert [s.strip() for s in listed.split(",")] == list(STRATEGIES.names())
    (layout,) = [line for line in (ROOT / "README.md").read_text().splitlines() if line.startswith("| `uav_tl/agent/`")]
    assert all(f"`{n}`" in layout for n in NETWORKS.names()), layout
