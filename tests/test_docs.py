"""The documentation cannot drift from the code: every command line it shows parses with that command's
own parser, and every Python example on the site is one that a test runs."""

import contextlib
import importlib
import io
import pathlib
import re
import shlex
from typing import Iterator, List, Tuple

import pytest

from sb3_vgcrl.zoo.cli import COMMAND_MODULES

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: what the site shows: the README (the front page), the docs pages (the manual), the results READMEs
#: (the results page links them) and the package's docstrings (the API pages render them)
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "docs").glob("*.rst")),
         *sorted((ROOT / "benchmarks" / "results").glob("**/README.md"))]
SOURCES = sorted((ROOT / "sb3_vgcrl").rglob("*.py"))
COMMAND = re.compile(r"^(?:[A-Z_]+=\S+ )*(?:python -m sb3_vgcrl\.(\w+)|sb3-vgcrl (\w+))(?: (.*))?$")
#: a usage line rather than an example: optional parts, alternatives, elisions, <placeholders>
PLACEHOLDER = re.compile(r"[\[\]<>{}|]|\.\.\.")

#: the Python examples of the site and the tests that run them: (file, the heading the block sits under)
TESTED_PYTHON = {
    ("README.md", "## Quick start: Python"): "tests/test_trust.py::test_the_first_python_example_runs",
    ("docs/quickstart.md", "## Python"): "tests/test_trust.py::test_the_first_python_example_runs",
    ("docs/own_q.md", "# Your own q, the normal prior"): "tests/test_trust.py::test_the_own_q_example_runs",
    ("docs/skills.md", "# Skills for goals"): "tests/test_envs.py (reaching a given x-y)",
    ("docs/callbacks.md", "# Callbacks, saving, loading, continuing (Python)"): "test_the_callbacks_page_example_runs",
}


def _code_lines(path: pathlib.Path) -> Iterator[str]:
    """The lines of code the page shows: fenced shell blocks and inline code spans of Markdown/reST,
    the indented literal lines of a docstring (continuations joined)."""
    text = re.sub(r"\\+\n\s*", " ", path.read_text())  # continuation lines (escaped once more in a docstring)
    if path.suffix == ".py":
        for line in text.splitlines():
            if line.startswith("    ") and (line.strip().startswith(("python -m sb3_vgcrl.", "sb3-vgcrl ")) or
                                            re.match(r"[A-Z_]+=\S+ python -m sb3_vgcrl\.", line.strip())):
                yield line.strip()
        return
    for block in re.finditer(r"```(?:bash|console|sh)?\n(.*?)```", text, re.S):
        yield from (line.strip() for line in block.group(1).splitlines())
    for span in re.finditer(r"``?([^`\n]+)``?", re.sub(r"```.*?```", "", text, flags=re.S)):
        yield span.group(1).strip()


def _commands() -> List[Tuple[str, str, List[str]]]:
    """``(where, module, argv)`` of every example command line on the site."""
    found = []
    for path in PAGES + SOURCES:
        for line in _code_lines(path):
            # a comment: after '#', or after two spaces and before anything but a flag
            line = re.split(r"\s+#|\s{2,}(?=[^-\s])|\s*(?:&&|;|\|\||>|2>)\s", line)[0].strip()
            match = COMMAND.match(line)
            if match is None or not match.group(3) or PLACEHOLDER.search(match.group(3)):
                continue  # a mention of the command, or its usage line
            argv = shlex.split(match.group(3))
            if not any(set(token) & set("-./=") for token in argv):
                continue  # "experts train": a command named in a sentence
            found.append((str(path.relative_to(ROOT)), match.group(1) or match.group(2), argv))
    return found


COMMANDS = _commands()


def test_the_site_shows_command_lines_of_every_command():
    assert len(COMMANDS) > 40
    shown = {module for _, module, _ in COMMANDS}
    assert {"train", "enjoy", "evaluate", "sweep", "tune", "table", "plot", "experts"} <= shown, shown


@pytest.mark.parametrize("where, module, argv", COMMANDS, ids=[f"{w}:{m}:{' '.join(a)[:60]}" for w, m, a in COMMANDS])
def test_every_command_line_shown_parses_with_its_parser(where, module, argv):
    """Flags renamed or removed, choices changed, values of the wrong type: the parser says so here."""
    parser = importlib.import_module(COMMAND_MODULES[module]).build_parser()
    errors = io.StringIO()
    try:
        with contextlib.redirect_stderr(errors), contextlib.redirect_stdout(io.StringIO()):
            parser.parse_args(argv)
    except SystemExit as stop:
        assert not stop.code, f"{where}: python -m sb3_vgcrl.{module} {' '.join(argv)}: {errors.getvalue().strip()}"


def test_every_python_example_of_the_site_is_run_by_a_test():
    blocks = []  # (file, heading): one entry per block, so two blocks under one heading both count
    for path in PAGES:
        text = path.read_text()
        for block in re.finditer(r"```python\n", text):
            headings = re.findall(r"^#+ .*$", re.sub(r"```.*?```", "", text[:block.start()], flags=re.S), re.M)
            blocks.append((str(path.relative_to(ROOT)), headings[-1] if headings else ""))
    assert blocks, "the README has Python examples"
    untested = [block for block in blocks if block not in TESTED_PYTHON or blocks.count(block) > 1]
    assert not untested, f"Python examples no test runs (add a test and list it in TESTED_PYTHON): {untested}"


@pytest.mark.slow
def test_the_callbacks_page_example_runs(tmp_path, monkeypatch):
    """docs/callbacks.md's example as written but for its budgets (each replacement must apply once)."""
    import math

    code = re.search(r"```python\n(.*?)```", (ROOT / "docs" / "callbacks.md").read_text(), re.S).group(1)
    budgets = {"learning_starts=1_000": "learning_starts=200", "n_eval_episodes=5": "n_eval_episodes=2",
               "eval_freq=2_000": "eval_freq=300", "SafeCheckpointCallback(2_000": "SafeCheckpointCallback(300",
               "model.learn(6_000, callback": "model.learn(600, callback", "model.learn(2_000, reset": "model.learn(300, reset",
               "num_timesteps == 8_000": "num_timesteps == 900", "n_eval_episodes=3)": "n_eval_episodes=1)"}
    for old, new in budgets.items():
        assert code.count(old) == 1, old
        code = code.replace(old, new)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "docs/callbacks.md", "exec"), namespace)
    model = namespace["model"]
    assert model.num_timesteps == 900 and model.posterior_n_updates > 0
    assert (tmp_path / "logs" / "best_model.zip").is_file() and (tmp_path / "point_vgcrl.zip").is_file()
    assert {p.name for p in (tmp_path / "logs" / "checkpoints").glob("*.zip")} >= {"rl_model_300_steps.zip", "rl_model_600_steps.zip"}
    assert math.isfinite(namespace["mean_return"])


#: a reST field of a docstring (``:param x:``, ``:return:``, ``:raises E:``)
FIELD = re.compile(r":(param|return|returns|raises|rtype|type)\b[^:\n]*:")


def test_docstring_fields_start_their_own_lines():
    """A field after text on its line, or on the line right after a paragraph, renders as raw text on the API pages."""
    import ast

    raw = []
    for path in SOURCES:
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            lines = (ast.get_docstring(node) or "").splitlines()
            for i, line in enumerate(lines):
                match = FIELD.search(line)
                if match is None:
                    continue
                j = i - 1  # the lines above, up to a blank one, must be fields or their indented continuations
                while j >= 0 and lines[j].strip() and not FIELD.match(lines[j].strip()) and lines[j].startswith(" "):
                    j -= 1
                after_text = j >= 0 and lines[j].strip() and not FIELD.match(lines[j].strip())
                if line[:match.start()].strip() or after_text:
                    raw.append(f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', 1)}: {line.strip()[:80]}")
    assert not raw, raw


@pytest.mark.slow
def test_the_api_pages_show_no_raw_fields_and_no_private_parameters(tmp_path):
    import subprocess
    import sys

    built = subprocess.run([sys.executable, "-m", "sphinx", "-q", "-b", "html", str(ROOT / "docs"), str(tmp_path)],
                           capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stderr[-2000:]
    pages = sorted((tmp_path / "api").glob("*.html"))
    assert len(pages) >= 6
    text = re.sub(r"<[^>]+>", "", "".join(page.read_text() for page in pages))
    assert not re.findall(r":(?:param|return|returns|raises)\b[^:\n]{0,40}:", text), "a docstring field rendered as text"
    assert "_init_setup_model" not in text


API_EXAMPLES = [(path.relative_to(ROOT).as_posix(), block.group(1)) for path in sorted((ROOT / "docs" / "api").glob("*.rst"))
                for block in re.finditer(r"\.\. code-block:: python\n\n((?:   .*\n|\n)+)", path.read_text())]


def test_every_api_page_has_an_example():
    pages = {path.relative_to(ROOT).as_posix() for path in (ROOT / "docs" / "api").glob("*.rst")}
    assert len(pages) >= 6 and pages == {where for where, _ in API_EXAMPLES}


@pytest.mark.parametrize("where, code", API_EXAMPLES, ids=[where for where, _ in API_EXAMPLES])
def test_the_api_pages_examples_run(tmp_path, monkeypatch, capsys, where, code):
    import textwrap

    monkeypatch.chdir(tmp_path)
    exec(compile(textwrap.dedent(code), where, "exec"), {})
    assert capsys.readouterr().out.strip(), "an example prints what it shows"


#: a pointer in a message or docstring to a page and, after a comma, one of its headings: "docs/install.md, Threads"
POINTER = re.compile(r"\b(README|docs/[\w/]+\.md|benchmarks/results/[\w/.+-]+\.md)(?:, ([A-Z][\w' -]*[\w']))?")


def _headings(page: pathlib.Path) -> List[str]:
    return [line.lstrip("#").strip() for line in page.read_text().splitlines() if line.startswith("#")]


def test_every_page_and_section_the_package_points_to_exists():
    """Messages send users to "docs/install.md, Threads" and the like: the page exists and has that heading."""
    pointers = {(path.relative_to(ROOT), match.group(1), match.group(2))
                for path in SOURCES for match in POINTER.finditer(path.read_text())}
    assert pointers, "the package points users to its pages"
    broken = []
    for source, page, section in sorted(pointers, key=str):
        target = ROOT / ("README.md" if page == "README" else page)
        if not target.is_file() or (section is not None and not any(h.startswith(section) for h in _headings(target))):
            broken.append(f"{source}: {page}, {section}")
    assert broken == []


def test_ci_runs_the_readmes_test_commands_and_names_existing_test_files():
    readme = (ROOT / "README.md").read_text()
    block = readme[readme.index("## Tests"):].split("```bash", 1)[1].split("```", 1)[0]
    suite = [line.split("#")[0].strip() for line in block.splitlines() if "--dist loadfile" in line]
    ci = (ROOT / ".ci" / "run").read_text()
    assert suite and all(command in ci for command in suite), "CI runs the README's suite command"
    named = set(re.findall(r"tests/[\w/]+\.py", ci))
    assert named and all((ROOT / path).is_file() for path in named), sorted(p for p in named if not (ROOT / p).is_file())
