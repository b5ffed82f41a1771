"""The documentation: the site builds, its links hold, and the text describes the project as it is.

What is read (`prose`): README.md, every Markdown file under docs/ and reports/, and the docstrings and
comments of every .py file under possjax/, envs/ and experiments/. The rules:

* No history (`HISTORY`): "issue 12", "Issue #12", "issues 14", "issue-15", "session 5", in any case. The
  history of the project lives in git and its commit messages, not in its text.
* No local paths (`LOCAL_PATH`): an absolute path under /work/, /tmp/, /home/, /Users/ or /root/. Example
  paths are relative (`outputs/my_run`) or placeholders (`RUN_DIR`, `/shared/possjax/...`).
* No file is named that the repository does not hold: the old design notes (`DESIGN`) are named nowhere in
  its tracked text unless a file of that name is in it.

What a newcomer meets: every table has a header row, every `folder/file.py` named is in the checkout, a page shows
the figures it names, the installed commands and their modules are listed, each command's options have help, and
every code block of README.md, docs/index.md and docs/guides/ runs at a tiny budget or says why not (the rules:
above `DOC_PAGES`).

`mkdocs build --strict` fails on a broken link or anchor, a page outside the nav, and a `::: object` or
`[name][object]` reference to a Python object that no longer exists; it is skipped, with the reason, when
the docs extra (`pip install -e ".[docs]"`) is not installed.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import importlib.util
import io
import os
import re
import shutil
import subprocess
import sys
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MARKDOWN_DIRS = ("docs", "reports")
CODE_DIRS = ("possjax", "envs", "experiments")

HISTORY = re.compile(r"\b(?:issue|session)s?[ \t#-]*\d+", re.IGNORECASE)
LOCAL_PATH = re.compile(r"(?<![\w.~$}/-])/(?:work|tmp|home|Users|root)/")
DESIGN = "design" + ".md"  # spelt apart so that this file does not name it either


def markdown_files() -> list[Path]:
    files = [ROOT / "README.md"]
    for folder in MARKDOWN_DIRS:
        # docs/reports links to reports/: read each file once, by its real path
        files += sorted({p.resolve() for p in (ROOT / folder).rglob("*.md")})
    return files


def docstrings_and_comments(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every docstring (module, class, function) and every comment of a Python file."""
    source = path.read_text(encoding="utf-8")
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)):
                found.append((first.lineno, first.value.value))
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            found.append((token.start[0], token.string))
    return found


@functools.lru_cache(maxsize=1)
def prose() -> list[tuple[str, int, str]]:
    """(file, line, text) of everything the rules read; a docstring counts from its first line."""
    texts = []
    for path in markdown_files():
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            texts.append((str(path.relative_to(ROOT)), number, line))
    for folder in CODE_DIRS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            for start, text in docstrings_and_comments(path):
                for offset, line in enumerate(text.splitlines()):
                    texts.append((str(path.relative_to(ROOT)), start + offset, line))
    return texts


def offences(pattern: re.Pattern) -> list[str]:
    return [f"{file}:{line}: {text.strip()}" for file, line, text in prose() if pattern.search(text)]


def test_the_text_tells_no_history():
    found = offences(HISTORY)
    assert not found, "history words (git keeps the history):\n" + "\n".join(found)


def test_the_text_names_no_local_paths():
    found = offences(LOCAL_PATH)
    assert not found, "absolute local paths (use a relative or placeholder path):\n" + "\n".join(found)


def test_the_rules_catch_what_they_mean():
    for text in ("issue 12", "see Issue #12", "issues 14 and 15", "the issue-15 runs", "Session 5"):
        assert HISTORY.search(text), text
    for text in ("an issue with 12 seeds", "one session", "issue tracker"):
        assert not HISTORY.search(text), text
    for text in ("hydra.run.dir=/tmp/m16/x", "/work/study18", "(/home/me/runs)"):
        assert LOCAL_PATH.search(text), text
    for text in ("outputs/x/tmp/y", "~/.cache/possjax", "/shared/possjax/xla", "$tmp/run", "${tmp}/run"):
        assert not LOCAL_PATH.search(text), text


def tracked_text_files() -> list[Path]:
    """The repository's files as git tracks them (every file but .git/ where git is not available)."""
    git = shutil.which("git")
    if git and (ROOT / ".git").exists():
        listed = subprocess.run([git, "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
        paths = [ROOT / name for name in listed.decode().split("\0") if name]
    else:
        paths = [p for p in ROOT.rglob("*") if ".git" not in p.parts]
    files = []
    for path in paths:
        if path.is_file() and not path.is_symlink() and path.suffix not in (".png", ".gif", ".whl"):
            files.append(path)
    return files


def test_no_file_names_the_missing_design_notes():
    if any(p.name == DESIGN for p in tracked_text_files()):
        pytest.skip(f"the repository holds a {DESIGN}")
    found = []
    for path in tracked_text_files():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        found += [f"{path.relative_to(ROOT)}:{n}" for n, line in enumerate(text.splitlines(), 1) if DESIGN in line]
    assert not found, f"{DESIGN} is not in the repository; point at docs/architecture.md instead:\n" + "\n".join(found)


LINK = re.compile(r"\]\(([^)\s]+)\)")


def test_the_readme_links_resolve():
    """Every relative link of README.md names a file of the repository (the site's links: mkdocs)."""
    broken = []
    for target in LINK.findall((ROOT / "README.md").read_text(encoding="utf-8")):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        if not (ROOT / target.split("#")[0]).exists():
            broken.append(target)
    assert not broken, f"README.md links to missing files: {broken}"


def test_the_readme_test_command_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    (line,) = [line for line in readme.splitlines() if "python -m pytest" in line and line.startswith("pip install")]
    install, test = (part.strip() for part in line.split("#")[0].split("&&"))
    extras = re.search(r'"\.\[([^\]]*)\]"', install).group(1)
    assert f'pip install -q -e ".[{extras}]"' in ci, f".ci/run must install the README's extras [{extras}]"
    assert test in ci.splitlines(), f".ci/run must run the README's test command: {test}"
    assert "docs" in extras.split(","), "the suite builds the docs, so the test command installs the docs extra"


def test_the_site_builds_strict(tmp_path):
    missing = [m for m in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python")
               if importlib.util.find_spec(m.split(".")[0]) is None
               or (m.count(".") and importlib.util.find_spec(m) is None)]
    if missing:
        pytest.skip(f"the docs extra is not installed (no {', '.join(missing)}): pip install -e \".[docs]\"")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    build = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", ROOT / "mkdocs.yml",
                            "--site-dir", tmp_path / "site"], cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=600)
    problems = [line for line in build.stderr.splitlines() if line.startswith(("WARNING", "ERROR"))]
    assert build.returncode == 0, "mkdocs build --strict failed:\n" + "\n".join(problems or [build.stderr[-3000:]])
    assert (tmp_path / "site" / "reference" / "training" / "index.html").is_file()
    unformatted = [line for line in build.stderr.splitlines() if "requires either Black or Ruff" in line]
    assert not unformatted, f"the docs extra installs ruff, which formats the signatures: {unformatted[0]}"


# --- What a newcomer meets when following the pages -----------------------------------------------------------

FENCE = re.compile(r"^(```|~~~)")


def outside_code(path: Path) -> list[tuple[int, str]]:
    """(line, text) of a Markdown file's lines outside its fenced code blocks."""
    lines, fenced = [], False
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if FENCE.match(line.strip()):
            fenced = not fenced
        elif not fenced:
            lines.append((number, line))
    return lines


def test_every_table_has_a_header_row():
    """A Markdown table renders only under a header row and its |---| line (else it is a paragraph of pipes)."""
    headless = []
    for path in markdown_files():
        previous = ""
        lines = outside_code(path)
        for index, (number, line) in enumerate(lines):
            starts = line.lstrip().startswith("|") and not previous.lstrip().startswith("|")
            if starts:
                following = lines[index + 1][1] if index + 1 < len(lines) else ""
                if not re.match(r"\s*\|(\s*:?-+:?\s*\|)+\s*$", following):
                    headless.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:80]}")
            previous = line
    assert not headless, "tables without a header row and |---| line:\n" + "\n".join(headless)


REPO_PATH = re.compile(r"(?<![\w./:-])((?:[\w-]+/)+[\w.-]+\.py)\b")


def test_the_python_files_the_pages_name_exist():
    """Every `folder/file.py` named in README.md and the pages is a file of the checkout (as named from its root:
    `envs/...`, `experiments/...`, not the installed `possjax/envs/...`)."""
    missing = []
    for path in markdown_files():
        for number, line in outside_code(path):
            for found in REPO_PATH.findall(line):
                if not (ROOT / found).is_file():
                    missing.append(f"{path.relative_to(ROOT)}:{number}: {found}")
    assert not missing, "paths that are not in the checkout:\n" + "\n".join(missing)


def test_the_path_rule_catches_what_it_means():
    assert REPO_PATH.findall("written on observations (`possjax/envs/termination.py`; Hopper") == [
        "possjax/envs/termination.py"]
    assert REPO_PATH.findall("by `experiments/launchers.py`) and tests/test_docs.py") == [
        "experiments/launchers.py", "tests/test_docs.py"]
    assert not REPO_PATH.findall("https://example.org/a/b.py, my_envs.py, possjax.envs.core")


def test_a_page_shows_the_figures_it_names():
    """A page that names a PNG lying beside it (`onestep.png`) shows it as an image."""
    hidden = []
    for path in markdown_files():
        text = path.read_text(encoding="utf-8")
        for name in sorted(set(re.findall(r"`([\w.-]+\.png)`", text))):
            if (path.parent / name).is_file() and not re.search(rf"!\[[^\]]*\]\({re.escape(name)}\)", text):
                hidden.append(f"{path.relative_to(ROOT)}: {name}")
    assert not hidden, "figures named but not shown (add ![what](name.png)):\n" + "\n".join(hidden)


def pyproject() -> dict:
    tomllib = pytest.importorskip("tomllib")
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_the_docs_name_every_installed_command_and_its_module():
    """docs/index.md lists every command `pip install` makes, and the API reference documents each one's module."""
    scripts = pyproject()["project"]["scripts"]
    install = (ROOT / "docs" / "index.md").read_text(encoding="utf-8")
    reference = (ROOT / "docs" / "reference" / "experiments.md").read_text(encoding="utf-8")
    unlisted = [name for name in scripts if f"`{name}`" not in install]
    assert not unlisted, f"docs/index.md's list of installed commands lacks {unlisted}"
    modules = [target.split(":")[0].removeprefix("possjax.") for target in scripts.values()]
    undocumented = [m for m in modules if not re.search(rf"^::: {re.escape(m)}$", reference, flags=re.M)]
    assert not undocumented, f"docs/reference/experiments.md documents no {undocumented}"


# The installed commands with an argparse parser (possjax-run's options are Hydra's): each option says what it
# does in --help.
ARGPARSE_COMMANDS = ("plot", "table", "render", "bench", "bench_env", "evaluate")


@pytest.mark.parametrize("name", ARGPARSE_COMMANDS)
def test_every_option_of_a_command_has_help(name, monkeypatch):
    import argparse

    module = importlib.import_module(f"possjax.experiments.{name}")

    class Built(Exception):
        pass

    def capture(parser, *args, **kwargs):
        raise Built(parser)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", capture)
    with pytest.raises(Built) as built:
        module.main([])
    parser = built.value.args[0]
    silent = [action.option_strings[-1] if action.option_strings else action.dest for action in parser._actions
              if not isinstance(action, argparse._HelpAction) and not action.help]
    assert not silent, f"possjax-{name.replace('_', '-')}: options without help text: {silent}"


def test_the_docs_extra_formats_signatures():
    """mkdocstrings formats the reference's signatures with black or ruff (else it says so and leaves them raw)."""
    docs = pyproject()["project"]["optional-dependencies"]["docs"]
    assert any(re.match(r"(black|ruff)\b", requirement) for requirement in docs), docs


def test_the_notebook_is_introduced_and_installable():
    """The README points a newcomer at the notebook and says how to run it, and that command's extra installs it."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "notebooks/thesis_figures.ipynb" in readme
    command = re.search(r'pip install -e "\.\[(\w+)\]"`? and\s+`(jupyter nbconvert [^`]+)`', readme)
    assert command, "the README says how to run the notebook: pip install -e \".[EXTRA]\" and jupyter nbconvert ..."
    extra, nbconvert = command.groups()
    requirements = pyproject()["project"]["optional-dependencies"].get(extra, [])
    assert any(r.startswith("nbconvert") for r in requirements), f"the {extra} extra does not install nbconvert"
    assert any(r.startswith("ipykernel") for r in requirements), f"the {extra} extra installs no kernel"
    assert (ROOT / nbconvert.split()[-1]).is_file()


# --- Every code block of the front pages and the guides runs, at a tiny budget ---------------------------------
#
# A block runs as written, in a fresh folder per page (the page's blocks in order, as a reader follows them), with
# these changes only: every `python -m experiments.run` command, and every `compose_config` call of a Python
# block, gets TINY_RUN's overrides (then the block's `with` ones) appended, which win over the block's own; a
# command of another script gets TINY_ARGS; `pip install` (what set up the environment the suite runs in) and
# `python -m pytest` (this suite) are left out; and placeholders name what the page made (PLACEHOLDERS).
#
# A comment on the line before a block's fence says how else to take it, in clauses separated by ";":
#   <!-- test: skip: REASON -->            not run (its `experiments.run` commands are checked as the CLI checks a
#                                           command line, where they parse)
#   <!-- test: not "TEXT": REASON -->       its commands that contain TEXT are checked, not run
#   <!-- test: with KEY=VALUE ... -->       more overrides for its runs
#   <!-- test: file NAME -->                the block is a file (a module later blocks import), written as NAME
#   <!-- test: process -->                  a Python block runs in a new Python process, as a script of its own
#   <!-- test: first: COMMAND -->           COMMAND runs first (e.g. the run the block reads)
# Every block of a language other than python and bash must be marked `skip` with its reason, but for one that only
# shows a file of the repository (`--8<-- "path"`: mkdocs' snippets, which fail the build on a missing file).

DOC_PAGES = ["README.md", "docs/index.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs/guides").glob("*.md"))]
# The keys that shape the programs are tests/conftest.py's SMALL_CARTPOLE_DQN's, so that in the whole suite a
# CartPole DQN here is the compiled program the other tests made; the benchmark gets the same ones.
SHAPES = ["algo.learning_starts=1000", "algo.buffer_size=5000", "algo.batch_size=64", "eval_episodes=2"]
TINY_RUN = ["total_steps=2000", *SHAPES, "log_every=500", "eval_every=0", "checkpoint_every=0", "compile_cache=null"]
TINY_ARGS = {"experiments.bench": ["--steps", "2000", *(arg for shape in SHAPES for arg in ("-o", shape))],
             "experiments.bench_env": ["--steps", "50", "--num-envs", "2", "--gym-seconds", "0.2"]}
MARKER = re.compile(r"^\s*<!--\s*test:(.*?)-->\s*$")
CLAUSE_START = r"(?:skip:|not \"|with |file |process\b|first:)"
FENCE_OPEN = re.compile(r"^(\s*)```(\w*)\s*$")
RUNNABLE = ("python", "bash")
SNIPPET = re.compile(r'--8<-- "[^"]+"')
TIMESTAMPED = re.compile(r"\b(outputs/[\w.:-]+)/\d{4}-\d\d-\d\d_\d\d-\d\d-\d\d-\d+\b")


def placeholders(arg: str) -> list[str]:
    """`multirun/<date-time>` and `outputs/NAME/<a date-time>`: the newest such folder made here; a glob: its
    matches."""
    import glob

    def newest(folder: str) -> str:
        found = sorted(Path(folder).iterdir(), key=lambda p: p.stat().st_mtime) if Path(folder).is_dir() else []
        assert found, f"{arg}: nothing under {folder}/ (the block needs a run made before it: add a first: clause)"
        return str(found[-1])

    arg = arg.replace("multirun/<date-time>", newest("multirun")) if "multirun/<date-time>" in arg else arg
    match = TIMESTAMPED.search(arg)
    if match:
        arg = arg.replace(match.group(0), newest(match.group(1)))
    if any(c in arg for c in "*?"):
        return sorted(glob.glob(arg)) or [arg]
    return [arg]


@dataclasses.dataclass
class Block:
    page: str
    line: int  # of its opening fence
    lang: str
    code: str
    skip: str | None = None  # the reason it is not run
    not_run: dict = dataclasses.field(default_factory=dict)  # {TEXT: reason}
    overrides: list = dataclasses.field(default_factory=list)
    file: str | None = None
    process: bool = False
    first: list = dataclasses.field(default_factory=list)

    @property
    def where(self) -> str:
        return f"{self.page}:{self.line}"


def parse_marker(block: Block, text: str) -> None:
    for clause in re.split(rf";\s*(?={CLAUSE_START})", text.strip()):
        clause = clause.strip()
        if clause.startswith("skip:"):
            block.skip = clause.removeprefix("skip:").strip()
            assert block.skip, f"{block.where}: skip: needs its reason"
        elif clause.startswith('not "'):
            text_, _, reason = clause.removeprefix('not "').partition('":')
            assert reason.strip(), f"{block.where}: not \"{text_}\": needs its reason"
            block.not_run[text_] = reason.strip()
        elif clause.startswith("with "):
            block.overrides += clause.removeprefix("with ").split()
        elif clause.startswith("file "):
            block.file = clause.removeprefix("file ").strip()
        elif clause == "process":
            block.process = True
        elif clause.startswith("first:"):
            block.first.append(clause.removeprefix("first:").strip())
        else:
            raise AssertionError(f"{block.where}: unknown clause in the test comment: {clause!r}")


def code_blocks(page: str) -> list[Block]:
    lines = (ROOT / page).read_text(encoding="utf-8").splitlines()
    found, index = [], 0
    while index < len(lines):
        opening = FENCE_OPEN.match(lines[index])
        if not opening:
            index += 1
            continue
        indent, lang = opening.groups()
        end = next(i for i in range(index + 1, len(lines)) if lines[i].strip() == "```")
        body = "\n".join(line[len(indent):] if line.startswith(indent) else line for line in lines[index + 1:end])
        block = Block(page, index + 1, lang, body + "\n")
        before = next((lines[i] for i in range(index - 1, -1, -1) if lines[i].strip()), "")
        marker = MARKER.match(before)
        if marker:
            parse_marker(block, marker.group(1))
        found.append(block)
        index = end + 1
    return found


def shell_commands(code: str) -> list[list[str]]:
    """A bash block's commands as argv lists: continuation lines joined, comments dropped, `NAME="..."`
    assignments expanded where `$NAME` is used, `a && b` two commands, a leading `nice -n N` dropped."""
    import shlex

    variables, out = {}, []
    for line in code.replace("\\\n", " ").splitlines():
        words = shlex.split(line, comments=True)
        if len(words) == 1 and re.fullmatch(r"[A-Za-z_]\w*=.*", words[0]):
            name, value = words[0].split("=", 1)
            variables[name] = shlex.split(value)
            continue
        expanded = [part for w in words for part in (variables[w[1:]] if w[:1] == "$" and w[1:] in variables else [w])]
        command = []
        for word in [*expanded, "&&"]:
            if word != "&&":
                command.append(word)
                continue
            if command[:1] == ["nice"]:
                command = command[3:] if command[1:2] == ["-n"] else command[1:]
            if command:
                out.append(command)
            command = []
    return out


def leaves_out(argv: list[str]) -> bool:
    return argv[:2] == ["pip", "install"] or argv[:3] == ["python", "-m", "pytest"]


def check_command_line(argv: list[str]) -> str | None:
    """What the CLI would refuse in an `experiments.run` command (None: it composes), or None where it does not
    parse as one (a synopsis with [options] or <placeholders>)."""
    from possjax.experiments.run import command_line_problem

    args = argv[3:]
    if any(a.startswith(("[", "<")) or "|" in a for a in args):
        return None
    return command_line_problem(args)  # a launcher's plugin may be missing here: the launchers extra


class Reader:
    """Runs a page's blocks in order in one folder."""

    def __init__(self, folder: Path, monkeypatch):
        self.folder, self.monkeypatch, self.namespace = folder, monkeypatch, {"__name__": "__main__"}

    def run_block(self, block: Block) -> None:
        for command in block.first:
            for argv in shell_commands(command):
                self.run_command(block, argv, [])
        if block.file:
            (self.folder / block.file).write_text(block.code, encoding="utf-8")
        elif block.lang == "python":
            self.run_python(block)
        else:
            for argv in shell_commands(block.code):
                if leaves_out(argv):
                    continue
                reason = next((r for text, r in block.not_run.items() if text in " ".join(argv)), None)
                if reason is None:
                    self.run_command(block, argv, block.overrides)
                elif argv[:3] == ["python", "-m", "experiments.run"]:
                    problem = check_command_line(argv)
                    assert problem is None, f"{block.where}: {' '.join(argv)}\nthe CLI refuses it: {problem}"

    def run_python(self, block: Block) -> None:
        extra = [*TINY_RUN, *block.overrides]
        if block.process:
            script = self.folder / "block.py"
            script.write_text(f"import possjax\n_compose = possjax.compose_config\n"
                              f"possjax.compose_config = lambda overrides, *a, **k: _compose([*overrides, *{extra!r}], "
                              f"*a, **k)\nexec(compile({block.code!r}, {block.where!r}, 'exec'), "
                              "{'__name__': '__main__'})\n", encoding="utf-8")
            env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(self.folder)])}
            out = subprocess.run([sys.executable, str(script)], cwd=self.folder, env=env, capture_output=True,
                                 text=True, timeout=600)
            assert out.returncode == 0, f"{block.where} in a new process:\n{out.stderr[-3000:]}"
            return
        import possjax

        compose = possjax.compose_config
        self.monkeypatch.setattr(possjax, "compose_config", lambda overrides, *a, **k: compose([*overrides, *extra],
                                                                                              *a, **k))
        try:
            exec(compile(block.code, block.where, "exec"), self.namespace)
        finally:
            self.monkeypatch.setattr(possjax, "compose_config", compose)

    def run_command(self, block: Block, argv: list[str], overrides: list[str]) -> None:
        assert argv[:2] == ["python", "-m"] and argv[2].startswith("experiments."), (
            f"{block.where}: {' '.join(argv)}: not a command this test runs; mark the block (<!-- test: skip: ... -->)")
        module, args = argv[2], [a for arg in argv[3:] for a in placeholders(arg)]
        shown = " ".join(argv)
        if module == "experiments.run":
            from possjax.experiments import run

            self.monkeypatch.setattr(sys, "argv", ["possjax-run", *args, *TINY_RUN, *overrides])
            try:
                run.main()
            except SystemExit as stop:
                assert stop.code in (0, None), f"{block.where}: {shown} exited {stop.code}"
        else:
            script = importlib.import_module(f"possjax.{module}")
            try:
                script.main([*args, *TINY_ARGS.get(module, [])])
            except SystemExit as stop:
                assert stop.code in (0, None), f"{block.where}: {shown} exited {stop.code}"


def test_every_block_is_runnable_or_says_why_not():
    """A block of another language than python or bash (a citation, an included yaml file) is marked skip with its
    reason; so is a bash block of commands this test cannot run; and every clause parses."""
    unmarked = []
    for page in DOC_PAGES:
        for block in code_blocks(page):
            if block.skip is None and block.file is None and block.lang not in RUNNABLE and not SNIPPET.fullmatch(
                    block.code.strip()):
                unmarked.append(f"{block.where}: a {block.lang or 'plain'} block")
            if block.skip is None and block.lang == "bash":
                for argv in shell_commands(block.code):
                    if not leaves_out(argv) and not (argv[:2] == ["python", "-m"]
                                                     and argv[2].startswith("experiments.")):
                        unmarked.append(f"{block.where}: {' '.join(argv)}")
            commands = [" ".join(argv) for argv in shell_commands(block.code)] if block.lang == "bash" else []
            unmarked += [f"{block.where}: not \"{text}\" matches none of its commands" for text in block.not_run
                         if not any(text in command for command in commands)]
    assert not unmarked, "blocks this test cannot run, not marked <!-- test: skip: REASON -->:\n" + "\n".join(unmarked)


@pytest.mark.parametrize("page", DOC_PAGES)
def test_the_pages_code_runs_as_written(page, tmp_path, monkeypatch):
    """Each block of the page runs, at a tiny budget, in the page's order (see the comment above for the rules);
    each skipped block's `experiments.run` commands at least compose as the CLI composes them."""
    from possjax import envs

    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(envs, "_REGISTRY", dict(envs._REGISTRY))  # a page's envs.register lasts for the page
    monkeypatch.setattr(envs, "_REGISTRATIONS", dict(envs._REGISTRATIONS))
    import logging
    import warnings

    from absl import logging as absl_logging

    # what the CLI sets for its process (experiments.cli.quiet_libraries), put back for the tests after this one
    monkeypatch.setattr(warnings, "formatwarning", warnings.formatwarning)
    levels = {name: logging.getLogger(name).level for name in ("", "jax")}
    verbosity = absl_logging.get_verbosity()
    modules = set(sys.modules)
    reader = Reader(tmp_path, monkeypatch)
    try:
        for block in code_blocks(page):
            if block.skip is None and (block.lang in RUNNABLE or block.file):
                reader.run_block(block)
            elif block.lang == "bash":
                for argv in shell_commands(block.code):
                    if argv[:3] == ["python", "-m", "experiments.run"]:
                        problem = check_command_line(argv)
                        assert problem is None, f"{block.where}: {' '.join(argv)}\nthe CLI refuses it: {problem}"
    finally:
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)
        absl_logging.set_verbosity(verbosity)
        for name in set(sys.modules) - modules:  # the page's own modules (my_envs) go with its folder
            if getattr(sys.modules[name], "__file__", None) and str(tmp_path) in str(sys.modules[name].__file__):
                del sys.modules[name]


def test_the_block_rules_catch_what_they_mean(tmp_path, monkeypatch):
    assert shell_commands('R="nice -n 10 python -m experiments.run total_steps=9"\n$R env=cartpole  # a comment\n'
                          'pip install -e . && python -m experiments.plot a \\\n    --x episodes\n') == [
        ["python", "-m", "experiments.run", "total_steps=9", "env=cartpole"], ["pip", "install", "-e", "."],
        ["python", "-m", "experiments.plot", "a", "--x", "episodes"]]
    assert "algo.no_such_key" in check_command_line(["python", "-m", "experiments.run", "algo=dqn",
                                                     "algo.no_such_key=1"])
    assert check_command_line(["python", "-m", "experiments.run", "--multirun", "env=cartpole", "algo=dqn,pdqn"]) is None
    assert check_command_line(["python", "-m", "experiments.run", "[algo.beta=1", "|", "algo.tau=2]"]) is None
    block = Block("page.md", 1, "bash", "")
    parse_marker(block, 'with num_seeds=1; not "env=hopper": MuJoCo; first: python -m experiments.run env=cartpole')
    assert (block.overrides, block.not_run, block.first) == (["num_seeds=1"], {"env=hopper": "MuJoCo"},
                                                             ["python -m experiments.run env=cartpole"])
    with pytest.raises(AssertionError, match="needs its reason"):
        parse_marker(Block("page.md", 1, "bash", ""), "skip:")
    monkeypatch.chdir(tmp_path)
    for name in ("2026-01-01_00-00-00-000000", "2026-01-02_00-00-00-000000"):
        (tmp_path / "outputs" / "cartpole-dqn" / name).mkdir(parents=True)
        os.utime(tmp_path / "outputs" / "cartpole-dqn" / name, (0, 0) if name.startswith("2026-01-01") else None)
    assert placeholders("resume=outputs/cartpole-dqn/2026-12-13_10-00-00-000000") == [
        "resume=outputs/cartpole-dqn/2026-01-02_00-00-00-000000"]
    with pytest.raises(AssertionError, match="nothing under multirun"):
        placeholders("multirun/<date-time>")
