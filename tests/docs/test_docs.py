"""The manual: the site builds strictly, its links resolve, and every command it quotes is real.

Commands are checked against the typer app itself (its subcommands and each one's options, as
`--help` lists them), so renaming an option without updating README.md or docs/ fails here.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
ENV = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "MPLBACKEND": "Agg"}


def mkdocs_build(config: Path, site: Path) -> subprocess.CompletedProcess[str]:
    """`mkdocs build --strict` of `config` into `site`, as `make docs` runs it."""
    cmd = [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "-d", str(site)]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=config.parent, env=ENV)


# --- the site --------------------------------------------------------------------------------


# the tests on `site` share one xdist worker, so `make test` builds it once, not once per worker
DOCS_SITE = pytest.mark.xdist_group("docs_site")


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The manual built strictly from this checkout (warnings, broken links and anchors fail)."""
    out = tmp_path_factory.mktemp("site")
    result = mkdocs_build(ROOT / "mkdocs.yml", out)
    assert result.returncode == 0, f"mkdocs build --strict failed:\n{result.stderr[-4000:]}"
    return out


def cli_commands() -> dict[str, list[str]]:
    """Each subcommand of the real `vilam-viz` app with the option strings it accepts."""
    import typer

    from vilam_viz.cli import app

    group = typer.main.get_command(app)
    commands = {"": _option_names(group)}
    for name, cmd in group.commands.items():  # type: ignore[attr-defined]
        commands[name] = _option_names(cmd)
    return commands


def _option_names(cmd: object) -> list[str]:
    names = ["--help"]
    for param in cmd.params:  # type: ignore[attr-defined]
        if param.param_type_name == "option":
            names += [*param.opts, *param.secondary_opts]
    return names


@DOCS_SITE
def test_site_builds_with_every_page(site: Path) -> None:
    for page in [p.stem for p in DOCS.glob("*.md") if p.stem != "index"]:
        assert (site / page / "index.html").exists(), page
    assert (site / "demo_attention_grid.jpg").exists()
    assert not (site / "hooks").exists(), "build helpers must not be published"


@DOCS_SITE
def test_cli_reference_is_every_commands_own_help(site: Path) -> None:
    html = (site / "cli" / "index.html").read_text(encoding="utf-8")
    for name, options in cli_commands().items():
        if name:
            assert f"Usage: vilam-viz {name} " in html, name
        for opt in options:
            assert opt in html, f"cli.md lacks {opt} of `vilam-viz {name}`"


@DOCS_SITE
def test_api_reference_is_built_from_docstrings(site: Path) -> None:
    from vilam_viz.recording import open_recording

    html = (site / "api" / "recording" / "index.html").read_text(encoding="utf-8")
    assert "open_recording" in html
    first_line = (open_recording.__doc__ or "").strip().splitlines()[0]
    assert first_line[:40] in html.replace("&#39;", "'").replace("&quot;", '"')
    for page in ["sim", "models", "vlm", "planning", "train", "metrics", "replay", "evaluate"]:
        assert "doc doc-object" in (site / "api" / page / "index.html").read_text(), page


def test_strict_build_fails_on_a_broken_link_and_anchor(tmp_path: Path) -> None:
    """The project's own validation settings turn a broken link and a broken anchor into errors."""
    ours = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    config = {k: ours[k] for k in ["site_name", "strict", "validation", "markdown_extensions"]}
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "index.md").write_text(
        "# Home\n\n## Here\n\n[fine](other.md#there) [gone](missing.md) [bad](other.md#nowhere)\n"
    )
    (tmp_path / "docs" / "other.md").write_text("# Other\n\n## There\n\n[back](index.md#here)\n")
    (tmp_path / "mkdocs.yml").write_text(yaml.safe_dump(config))
    result = mkdocs_build(tmp_path / "mkdocs.yml", tmp_path / "site")
    assert result.returncode != 0
    assert "missing.md" in result.stderr
    assert "#nowhere" in result.stderr
    assert "#there" not in result.stderr


# --- README.md links -------------------------------------------------------------------------

LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def slug(heading: str) -> str:
    """A heading's anchor as GitHub and MkDocs' toc both write it (for the headings used here)."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    text = re.sub(r"[^\w\s-]", "", text)
    return re.sub(r"\s", "-", text.strip())


def anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.DOTALL)
    return {slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.*)$", text, re.MULTILINE)}


def test_readme_relative_links_exist() -> None:
    readme = ROOT / "README.md"
    targets = LINK.findall(readme.read_text(encoding="utf-8"))
    assert len(targets) > 10
    broken = []
    for target in targets:
        if re.match(r"[a-z]+:", target):
            continue  # http(s), mailto: not checked offline
        path, _, anchor = target.partition("#")
        file = (readme.parent / path) if path else readme
        if not file.exists():
            broken.append(f"{target}: no such file")
        elif anchor and file.suffix == ".md" and anchor not in anchors(file):
            broken.append(f"{target}: no heading #{anchor} in {file.relative_to(ROOT)}")
    assert not broken, "README.md has broken links:\n" + "\n".join(broken)


def test_slug_matches_mkdocs() -> None:
    from markdown.extensions.toc import slugify

    for heading in ["Method: frontiers, P(f) and A_vlm", "What is real and what is a stand-in"]:
        assert slug(heading) == slugify(heading, "-")


# --- commands quoted in README.md and docs/*.md ----------------------------------------------


@dataclass(frozen=True)
class Quoted:
    where: str
    text: str


def quoted_commands(page: Path) -> list[Quoted]:
    """Every `vilam-viz ...` command line in a page: shell blocks and inline code."""
    out: list[Quoted] = []
    text = page.read_text(encoding="utf-8")
    rel = page.relative_to(ROOT)
    blocks = list(re.finditer(r"^ *```(\w*)\n(.*?)^ *```", text, re.DOTALL | re.MULTILINE))
    for block in blocks:
        if block.group(1) not in ("bash", "console", "sh", "shell", ""):
            continue
        lineno = text.count("\n", 0, block.start(2)) + 1
        joined = block.group(2).replace("\\\n", " ")
        for i, line in enumerate(joined.splitlines()):
            line = re.sub(r"^\$\s+", "", line.strip())
            line = re.sub(r"\s#\s.*$", "", line)  # a trailing shell comment
            for part in re.split(r"&&|;|\|\s", line):
                if re.match(r"\s*vilam-viz\s", part):
                    out.append(Quoted(f"{rel}:{lineno + i}", part.strip()))
    prose = text
    for block in reversed(blocks):
        prose = prose[: block.start()] + "\n" * block.group(0).count("\n") + prose[block.end() :]
    for m in re.finditer(r"`(vilam-viz\s[^`]*)`", prose):
        out.append(Quoted(f"{rel}:{prose.count(chr(10), 0, m.start()) + 1}", m.group(1)))
    return out


def check_command(quoted: Quoted, commands: dict[str, list[str]]) -> list[str]:
    """Problems with one quoted command: an unknown subcommand or an option it does not take."""
    try:
        words = shlex.split(quoted.text.replace("[", " ").replace("]", " ").replace("|", " "))
    except ValueError:
        words = quoted.text.split()
    words = words[1:]
    problems = []
    while words and words[0].startswith("-"):  # options of `vilam-viz` itself
        if words[0] not in commands[""]:
            problems.append(f"{quoted.where}: `{quoted.text}`: vilam-viz has no option {words[0]}")
        words = words[1:]
    if not words or not re.fullmatch(r"[a-z][a-z-]*", words[0]):
        return problems  # `vilam-viz --debug ...`: no subcommand named
    name, rest = words[0], words[1:]
    if name not in commands:
        known = ", ".join(sorted(c for c in commands if c))
        return [*problems, f"{quoted.where}: `{quoted.text}`: no subcommand {name!r} ({known})"]
    for word in rest:
        opt = word.split("=", 1)[0]
        if re.fullmatch(r"--?[a-zA-Z][\w-]*", opt) and opt not in commands[name]:
            problems.append(
                f"{quoted.where}: `{quoted.text}`: `vilam-viz {name}` has no option {opt}"
                f" (its --help lists {', '.join(commands[name])})"
            )
    return problems


def test_every_quoted_command_is_real() -> None:
    commands = cli_commands()
    quoted = [q for page in PAGES for q in quoted_commands(page)]
    assert len(quoted) > 40, "the command extraction found too few commands"
    assert {q.text.split()[1] for q in quoted} >= {c for c in commands if c}, (
        "every subcommand is quoted somewhere in the manual"
    )
    problems = [p for q in quoted for p in check_command(q, commands)]
    assert not problems, "\n".join(problems)


def test_command_check_catches_unknown_commands_and_options() -> None:
    commands = cli_commands()
    assert check_command(Quoted("x", "vilam-viz replay run.bag --out runs/x"), commands) == []
    assert check_command(Quoted("x", "vilam-viz --debug ..."), commands) == []
    assert check_command(Quoted("x", "vilam-viz replay run.bag --frobnicate 3"), commands)
    assert check_command(Quoted("x", "vilam-viz replay [--vlm oracle|x] [--nope]"), commands)
    assert check_command(Quoted("x", "vilam-viz replayy run.bag"), commands)
    assert check_command(Quoted("x", "vilam-viz --nope replay run.bag"), commands)


def test_quoted_make_targets_exist() -> None:
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    targets = set(re.findall(r"^([a-z][\w-]*)\s*:", makefile, re.MULTILINE))
    quoted = set()
    for page in PAGES:
        text = page.read_text(encoding="utf-8")  # `make X` in inline code, or a line of a block
        quoted |= set(re.findall(r"(?:^|`)\s*make ([a-z][\w-]*)", text, re.MULTILINE))
    assert quoted, "no `make` command quoted"
    missing = sorted(quoted - targets)
    assert not missing, f"make targets quoted in the manual but not in the Makefile: {missing}"


# --- files and modules quoted in README.md and docs/*.md -------------------------------------

PACKAGE = ROOT / "vilam_viz"
STAGES = sorted(p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists())
ROOTS = ("vilam_viz/", "configs/", "benchmarks/", "tests/", "recordings/", "docs/")


def quoted_paths(text: str) -> set[str]:
    """Repository paths quoted in a page: `configs/x.yaml`, `vilam_viz/a/b.py`, `planning/dwa.py`."""
    found = set()
    for m in re.finditer(r"(?<![\w./-])((?:[a-z_]+/)+[\w.{},*-]*)", text):
        path = m.group(1).rstrip(".,")
        if re.search(r"--(out|export|salvage)[ =]$", text[max(0, m.start() - 10) : m.start()]):
            continue  # a file the command writes
        if path.startswith(ROOTS):
            found.add(path)
        elif path.split("/")[0] in STAGES and path.endswith(".py"):
            found.add(f"vilam_viz/{path}")  # `planning/dwa.py`: a stage's module
    return found


def quoted_imports(text: str) -> set[tuple[str, str]]:
    """(module, name) of every `from vilam_viz... import a, b` in a page's code."""
    out = set()
    for m in re.finditer(r"from (vilam_viz(?:\.\w+)*) import ([\w, ]+)", text):
        out |= {(m.group(1), name.strip()) for name in m.group(2).split(",") if name.strip()}
    return out


def module_file(module: str) -> Path | None:
    base = ROOT / module.replace(".", "/")
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.exists():
            return candidate
    return None


def test_quoted_paths_and_imports_exist() -> None:
    """A page that names a module, preset or benchmark that moved or went away fails here."""
    problems = []
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        rel = page.relative_to(ROOT)
        for path in sorted(quoted_paths(text)):
            if not re.search(r"[*{}<>]|NAME|NNN", path) and not (ROOT / path).exists():
                problems.append(f"{rel}: `{path}` does not exist")
        for module, name in sorted(quoted_imports(text)):
            file = module_file(module)
            if file is None:
                problems.append(f"{rel}: `from {module} import {name}`: no module {module}")
            elif not re.search(rf"\b{name}\b", file.read_text(encoding="utf-8")):
                problems.append(f"{rel}: `from {module} import {name}`: {module} has no {name}")
    assert not problems, "\n".join(problems)
