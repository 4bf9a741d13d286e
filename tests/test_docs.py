"""The user documents: links resolve, the READMEs stay short, every command is documented.

README.md is the front page (what it is, the two commands, the API in brief, the
layout); the details live in docs/*.md and the firmware guide in csrc/README.md.
These tests keep that split honest: every relative link (and ``file.md#anchor``
link, GitHub's heading slugs) resolves, the two READMEs stay within their size, no
document names tracker numbers, docs/cli.md has a section per command naming each of
its options, and the names the documents show exist in the package.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path
from urllib.parse import unquote

import pytest

from tsgyro_rt.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
CSRC_README = ROOT / "csrc" / "README.md"
DOCS = ROOT / "docs"

#: Size limits in bytes: a front page and a drop-in guide, not the manual.
README_MAX_BYTES = 10_000
CSRC_README_MAX_BYTES = 8_000

_FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")
_HEADING = re.compile(r"^ {0,3}(#{1,6})[ \t]+(.*?)[ \t]*#*[ \t]*$")
_CODE_SPAN = re.compile(r"(`+)(.+?)\1")
_INLINE_LINK = re.compile(r"!?\[((?:[^\[\]]|\[[^\]]*\])*)\]\(\s*<?([^)\s>]*)>?(?:\s+\"[^\"]*\")?\s*\)")
_REF_DEF = re.compile(r"^ {0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+\"[^\"]*\")?\s*$")
_HTML_REF = re.compile(r"<(?:a|img)\b[^>]*?\b(?:href|src)=\"([^\"]*)\"", re.I)
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:|^//")
_ISSUE = re.compile(r"issue[ -]?#?[0-9]", re.I)


def linked_documents() -> list[Path]:
    """The documents whose links are checked: both READMEs and docs/*.md."""
    return [README, CSRC_README, *sorted(DOCS.glob("*.md"))]


def prose_documents() -> list[Path]:
    """The documents that must not name tracker numbers."""
    return [README, ROOT / "DESIGN.md", *sorted(DOCS.glob("*.md")), *sorted((ROOT / "csrc").glob("*.md"))]


def prose_lines(text: str) -> list[str]:
    """The lines of a Markdown text outside fenced code blocks."""
    out: list[str] = []
    fence: str | None = None
    for line in text.splitlines():
        m = _FENCE.match(line)
        if fence is None:
            if m:
                fence = m.group(1)
                continue
            out.append(line)
        elif m and m.group(1)[0] == fence[0] and len(m.group(1)) >= len(fence) and not line.strip()[len(m.group(1)):]:
            fence = None
    return out


def github_slug(heading: str) -> str:
    """The anchor GitHub gives a heading: markup removed, lowercase, punctuation dropped, spaces to '-'.

    Parameters
    ----------
    heading : str
        The heading's text (without the leading ``#``).

    Returns
    -------
    str
    """
    text = _CODE_SPAN.sub(lambda m: m.group(2), heading)
    text = _INLINE_LINK.sub(lambda m: m.group(1), text)
    text = re.sub(r"<[^>]+>", "", text).replace("*", "")
    text = re.sub(r"[^\w\- ]", "", text.strip().lower())
    return text.replace(" ", "-")


def anchors(text: str) -> set[str]:
    """Every heading anchor of a Markdown text (repeated headings get -1, -2, ... as on GitHub)."""
    seen: dict[str, int] = {}
    out: set[str] = set()
    for line in prose_lines(text):
        m = _HEADING.match(line)
        if not m:
            continue
        slug = github_slug(m.group(2))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def link_targets(text: str) -> list[str]:
    """Targets of the inline, reference-style and HTML links and images outside code."""
    targets: list[str] = []
    for line in prose_lines(text):
        m = _REF_DEF.match(line)
        if m:
            targets.append(m.group(1))
            continue
        line = _CODE_SPAN.sub("", line)
        targets += [m.group(2) for m in _INLINE_LINK.finditer(line)]
        targets += _HTML_REF.findall(line)
    return targets


def broken_links(doc: Path, root: Path = ROOT) -> list[str]:
    """The relative links of ``doc`` that do not resolve to a file (or to a heading of it).

    Parameters
    ----------
    doc : Path
        A Markdown file.
    root : Path
        The folder the messages name files relative to.

    Returns
    -------
    list of str
        One ``FILE: TARGET: reason`` line per broken link.
    """
    bad: list[str] = []
    text = doc.read_text(encoding="utf-8")
    where = doc.relative_to(root)
    for target in link_targets(text):
        if not target or _SCHEME.match(target):
            continue
        path, _, anchor = target.partition("#")
        dest = (doc.parent / unquote(path)).resolve() if path else doc
        if not dest.exists():
            bad.append(f"{where}: {target}: no such file")
            continue
        if anchor:
            if dest.suffix != ".md" or not dest.is_file():
                bad.append(f"{where}: {target}: an anchor into a file that is not Markdown")
            elif unquote(anchor).lower() not in anchors(dest.read_text(encoding="utf-8")):
                bad.append(f"{where}: {target}: no heading with that anchor in {dest.name}")
    return bad


def test_github_slugs():
    """The anchors GitHub generates for the kinds of heading these documents use."""
    assert github_slug("`tsgyro-rt synth`") == "tsgyro-rt-synth"
    assert github_slug("Fast sig^alpha (float)") == "fast-sigalpha-float"
    assert github_slug("Fast powers in the step: `-DTSG_FAST_POW`") == "fast-powers-in-the-step--dtsg_fast_pow"
    assert github_slug("The float build's caveats") == "the-float-builds-caveats"
    assert github_slug("Cortex-M4F (emulated): instructions and cycles") == "cortex-m4f-emulated-instructions-and-cycles"
    assert github_slug("csrc/ — the control law") == "csrc--the-control-law"
    assert github_slug("See [the spec](DESIGN.md) **now**") == "see-the-spec-now"
    assert anchors("# A\n## A\n```sh\n# A\n```\n## A #\n") == {"a", "a-1", "a-2"}


def test_link_checker_finds_broken_links(tmp_path):
    """A missing file, a missing anchor and an anchor hidden in a code block are reported; code is not a link."""
    (tmp_path / "other.md").write_text("# Real heading\n```sh\n# not a heading\n```\n", encoding="utf-8")
    (tmp_path / "img.png").write_bytes(b"\x89PNG")
    doc = tmp_path / "doc.md"
    doc.write_text(
        "# Top\n"
        "[ok](other.md) [ok](other.md#real-heading) [ok](#top) ![ok](img.png) [web](https://example.org/x)\n"
        "[gone](missing.md) [bad anchor](other.md#no-such) [code](other.md#not-a-heading) [self](#nowhere)\n"
        "[png anchor](img.png#x)\n"
        "`[not a link](nothing.md)`\n"
        "```md\n[not a link](nothing.md)\n```\n"
        "[ref]: gone-too.md\n", encoding="utf-8")
    bad = broken_links(doc, tmp_path)
    assert [b.split(": ")[1] for b in bad] == ["missing.md", "other.md#no-such", "other.md#not-a-heading",
                                                "#nowhere", "img.png#x", "gone-too.md"]


@pytest.mark.parametrize("doc", linked_documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(doc):
    """Every relative link of the user documents names an existing file and, with #anchor, a heading of it."""
    assert doc.is_file(), f"{doc.relative_to(ROOT)} is missing"
    bad = broken_links(doc)
    assert not bad, "broken links:\n" + "\n".join(bad)


def test_documents_exist():
    """The documents README.md links to as the user documentation."""
    for name in ("cli", "performance", "firmware", "verification", "migration"):
        assert (DOCS / f"{name}.md").is_file(), f"docs/{name}.md is missing"
    assert (DOCS / "img").is_dir()


def test_readme_sizes():
    """README.md is a front page (<= 10,000 bytes) and csrc/README.md a drop-in guide (<= 8,000)."""
    for doc, limit in ((README, README_MAX_BYTES), (CSRC_README, CSRC_README_MAX_BYTES)):
        size = len(doc.read_bytes())
        assert size <= limit, f"{doc.relative_to(ROOT)} is {size} bytes, more than {limit}: move details to docs/"


@pytest.mark.parametrize("doc", prose_documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_issue_numbers(doc):
    """Documents say what a change is for, not which tracker entry asked for it."""
    text = doc.read_text(encoding="utf-8")
    hits = [line for line in text.splitlines() if _ISSUE.search(line)]
    assert not hits, f"{doc.relative_to(ROOT)} names issue numbers:\n" + "\n".join(hits)


def test_readme_has_the_two_commands():
    """README.md shows `make demo` and `make test`, the Makefile has both targets, and how they run on a fresh clone."""
    text = README.read_text(encoding="utf-8")
    block = re.search(r"```sh\n(.*?)```", text, re.S)
    assert block is not None, "README.md has no sh block"
    assert re.search(r"^make demo\b", block.group(1), re.M) and re.search(r"^make test\b", block.group(1), re.M)
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^demo:", makefile, re.M) and re.search(r"^test:", makefile, re.M)
    assert "from a fresh clone" in text and "python3 -m venv" in text


def _subcommands() -> dict[str, list[str]]:
    """Each sub-command of ``tsgyro-rt`` and its long options."""
    ap = build_parser()
    sub = next(a for a in ap._actions if a.__class__.__name__ == "_SubParsersAction")
    return {name: sorted(o for a in p._actions for o in a.option_strings if o.startswith("--") and o != "--help")
            for name, p in sub.choices.items()}


def _sections(text: str, level: str = "## ") -> dict[str, str]:
    """Markdown text split at headings of one level: heading text -> body up to the next such heading."""
    out: dict[str, str] = {}
    name, body = None, []
    for line in text.splitlines():
        if line.startswith(level):
            if name is not None:
                out[name] = "\n".join(body)
            name, body = line[len(level):].strip(), []
        else:
            body.append(line)
    if name is not None:
        out[name] = "\n".join(body)
    return out


def test_cli_doc_has_a_section_per_command_with_its_options():
    """docs/cli.md: one '## `tsgyro-rt NAME`' section per sub-command, naming every option of that command."""
    sections = _sections((DOCS / "cli.md").read_text(encoding="utf-8"))
    commands = _subcommands()
    assert set(commands) >= {"synth", "replay", "vectors", "compare", "sil", "bench"}
    for name, options in commands.items():
        body = sections.get(f"`tsgyro-rt {name}`")
        assert body is not None, f"docs/cli.md has no section '## `tsgyro-rt {name}`'"
        missing = [o for o in options if not re.search(re.escape(o) + r"(?![\w-])", body)]
        assert not missing, f"docs/cli.md, tsgyro-rt {name}: options not documented: {missing}"
    assert "Rules every command keeps for its files" in sections


def test_readme_api_names_exist():
    """The names README.md's API example uses are the package's lazy re-exports."""
    import tsgyro_rt

    text = README.read_text(encoding="utf-8")
    used = set(re.findall(r"\btsg\.([A-Za-z_]\w*)", text))
    assert {"load_design", "synthesize", "write_artifacts", "Controller", "ReferenceController",
            "load_scenario", "run_sil", "from_synthesis"} <= used
    assert used <= set(tsgyro_rt.__all__), f"not exported by tsgyro_rt: {sorted(used - set(tsgyro_rt.__all__))}"


def _resolves(dotted: str) -> bool:
    """Whether ``pkg.module.attr`` names an importable module or an attribute of one."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_migration_table_names():
    """docs/migration.md: every module-level name in the 'before' column is gone, every one in 'now' exists."""
    rows = [line.split("|")[1:3] for line in (DOCS / "migration.md").read_text(encoding="utf-8").splitlines()
            if line.startswith("| ") and not line.startswith("| before")]
    name = re.compile(r"\btsgyro_rt(?:\.\w+)+")
    before = {n for b, _ in rows for n in name.findall(b) if n.count(".") >= 2}
    now = {n for _, a in rows for n in name.findall(a)}
    assert before and now
    assert not [n for n in sorted(before) if _resolves(n)], "old names still exist"
    assert not [n for n in sorted(now) if not _resolves(n)], "new names missing"
