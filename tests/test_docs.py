"""The docs: the config reference is the one the schema generates, every link and file path
they name exists, and they stand alone (dated by day and commit, no outside files cited)."""

import re
from pathlib import Path

import pytest

from sphks.config import reference_markdown

ROOT = Path(__file__).parent.parent
RESULTS, EXPERIMENTS = ROOT / "benchmarks" / "RESULTS.md", ROOT / "experiments" / "README.md"
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), RESULTS, EXPERIMENTS]
DATED_LOGS = [RESULTS, EXPERIMENTS, ROOT / "docs" / "history.md",
              ROOT / "docs" / "calibration_log.md"]
MARKDOWN_LINK = re.compile(r"\]\(([^)\s]+)\)")
# work labelled by its order instead of its date and commit, or a file outside the repository
# (each written in two parts, so that a search of the tree for the words finds only real uses)
UNDATED_OR_OUTSIDE = re.compile("sess" "ion|SP" "EC\\.md", re.IGNORECASE)
# a path in backticks: at least one folder, a file suffix, nothing to fill in
QUOTED_PATH = re.compile(
    r"`((?:\.\./)?[A-Za-z0-9_.-]+(?:/[A-Za-z0-9_.-]+)+\.(?:md|py|toml|json|sh|png|csv))`")


def test_config_reference_is_current():
    text = (ROOT / "docs" / "config.md").read_text()
    start = text.index("tests/test_docs.py keeps it in sync -->") + len(
        "tests/test_docs.py keeps it in sync -->")
    end = text.index("<!-- end of generated reference -->")
    assert text[start:end].strip() == reference_markdown().strip()


def _exists(doc, target):
    target = target.split("#")[0]
    return not target or (doc.parent / target).exists() or (ROOT / target).exists()


def test_links_and_quoted_paths_point_to_files_that_exist():
    missing = []
    for doc in DOCS:
        text = doc.read_text()
        for target in MARKDOWN_LINK.findall(text):
            if "://" not in target and not _exists(doc, target):
                missing.append(f"{doc.relative_to(ROOT)}: link {target}")
        if doc in DATED_LOGS:  # a dated entry names the files as they were then
            continue
        for path in QUOTED_PATH.findall(text):
            if not _exists(doc, path):
                missing.append(f"{doc.relative_to(ROOT)}: `{path}`")
    assert not missing, "\n".join(missing)


def test_docs_are_dated_and_cite_nothing_outside_the_repository():
    texts = [ROOT / "README.md", *(ROOT / "benchmarks").rglob("*"),
             *(ROOT / "docs").rglob("*"), *(ROOT / "experiments").rglob("*")]
    found = []
    for path in texts:
        if not path.is_file() or path.suffix in {".png", ".pdf", ".h5"}:
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if UNDATED_OR_OUTSIDE.search(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:80]}")
    assert not found, "\n".join(found)


RESULTS_DIR = ROOT / "experiments" / "results"
INDEX = RESULTS_DIR / "INDEX.md"


def index_patterns() -> list[str]:
    """The first column's paths of experiments/results/INDEX.md's table: a file, a glob
    (``STEM.*``, ``STEM*``) or a folder (``name/``), relative to experiments/results."""
    patterns = []
    for line in INDEX.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.startswith("|") or cells[0] in ("file", "") or set(cells[0]) <= set("-"):
            continue
        patterns += re.findall(r"`([^`]+)`", cells[0])
    return patterns


def _covers(pattern: str, name: str) -> bool:
    import fnmatch
    if pattern.endswith("/"):
        return name.startswith(pattern)
    return fnmatch.fnmatchcase(name, pattern) if "*" in pattern else name == pattern


def test_every_result_has_a_row_in_the_index_and_every_row_a_result():
    names = sorted(p.relative_to(RESULTS_DIR).as_posix() for p in RESULTS_DIR.rglob("*")
                   if p.is_file() and p != INDEX)
    patterns = index_patterns()
    assert len(patterns) > 10
    unlisted = [n for n in names if not any(_covers(p, n) for p in patterns)]
    assert not unlisted, ("experiments/results files without a row in INDEX.md: "
                          + ", ".join(unlisted))
    empty = [p for p in patterns if not any(_covers(p, n) for n in names)]
    assert not empty, "INDEX.md rows naming no file: " + ", ".join(empty)
    for line in INDEX.read_text().splitlines():   # six columns: file .. status
        if line.startswith("| `"):
            assert line.count(" | ") == 5, line[:80]


# --- the tutorial's and the README's command lines and snippets, against the tool -------

TESTED = [ROOT / "README.md", ROOT / "docs" / "tutorial.md"]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
# a synopsis line of the README's command list: placeholders, optional parts, choices
SYNOPSIS = re.compile(r"\[|\||\b(?:CONFIG|RUN\.h5|COMMAND|N|S|H|K)\b")
# a file name quoted as written: quick.csv, quick_wall_calibration.{h5,json,md}; not
# STEM.unstable.h5's tail
OUTPUT_NAME = re.compile(
    r"(?<![\w.])([a-z]\w*(?:\.\{[\w,]+\}|[\w.]*\.(?:h5|csv|png|json|md|xdmf)))\b")


def _blocks(doc: Path, languages: tuple[str, ...]) -> list[str]:
    return [body for lang, body in FENCE.findall(doc.read_text()) if lang in languages]


def _command_lines(doc: Path) -> list[tuple[list[str], list[str]]]:
    """Every ``sphks ...`` command of the shell blocks of ``doc``: (its words after
    ``sphks``, the comment lines that follow it: what the text says it prints)."""
    import shlex

    found = []
    for body in _blocks(doc, ("bash", "")):
        lines = body.splitlines()
        for k, line in enumerate(lines):
            if line.lstrip().startswith("#"):
                continue
            after = [s.strip()[1:].strip() for s in lines[k + 1:]]
            after = after[:next((i for i, s in enumerate(lines[k + 1:])
                                 if not s.strip().startswith("#")), len(after))]
            comment = line.split("#", 1)[1] if "#" in line else ""
            for part in line.split("#", 1)[0].split("&&"):
                words = shlex.split(part)
                if words[:1] == ["sphks"]:
                    found.append((words[1:], [comment.strip(), *after]))
    return found


def _parse(words: list[str]):
    """``sphks.cli``'s parser on ``words`` (no command run); None for --help."""
    import contextlib
    import io

    from sphks.cli import _parser

    if "--help" in words:
        with contextlib.redirect_stdout(io.StringIO()), pytest.raises(SystemExit) as done:
            _parser().parse_args(words)
        assert done.value.code == 0, words
        return None
    return _parser().parse_args(words)


def _subparser(command: str):
    from sphks.cli import _parser

    parser = _parser()
    actions = [a for a in parser._actions if a.dest == "command"]
    return parser if command == "" else actions[0].choices[command]


def _outputs(args, cfg, sweeps: set[str]) -> list[str]:
    """The files the parsed command writes (the paths functions the commands use)."""
    from sphks.calibration.report import report_paths
    from sphks.io.paths import derived_files

    if args.command == "run":
        return [args.output or cfg["run"]["output"]]
    if args.command == "calibrate":
        return report_paths(args.output or cfg["calibration"]["output"], args.pdf)
    if args.command == "sweep":
        return derived_files("sweep", args.output or cfg["sweep"]["output"])
    if args.command == "plot":
        return derived_files("plot sweep" if args.run in sweeps else "plot", args.run)
    if args.command == "export" and args.format == "xdmf":
        return derived_files("export", args.run)
    return derived_files(args.command, args.run) if args.command == "analyze" else []


def _documented_commands(doc: Path):
    """(words, comments, parsed args, config) of each runnable command line of ``doc``."""
    from sphks.config import load

    out = []
    for words, comments in _command_lines(doc):
        if SYNOPSIS.search(" ".join(words)):
            continue
        args = _parse(words)
        if args is None:
            continue
        config = getattr(args, "config", None)
        cfg = None
        if config is not None:
            assert (ROOT / config).is_file(), f"{doc.name}: sphks {' '.join(words)}: no {config}"
            cfg = load(str(ROOT / config), [])[0]
        out.append((words, comments, args, cfg))
    return out


@pytest.mark.parametrize("doc", TESTED, ids=lambda d: d.name)
def test_every_documented_command_line_parses_and_names_what_exists(doc):
    """Each ``sphks ...`` line parses with the real parser (a synopsis line: each of its
    flags is its command's), names config files that exist, and reads only files an earlier
    line of the same text writes."""
    from sphks.cli import _parser

    lines = _command_lines(doc)
    assert lines, doc
    written: set[str] = set()
    sweeps: set[str] = set()
    for words, _ in lines:
        if SYNOPSIS.search(" ".join(words)):
            commands = _subparser("")._subparsers._group_actions[0].choices
            command = next((w for w in words if w in commands), "")
            flags = {o for a in _subparser(command)._actions for o in a.option_strings}
            flags |= {o for a in _parser()._actions for o in a.option_strings}
            named = set(re.findall(r"--[a-z][a-z-]*", " ".join(words)))
            assert named <= flags, (doc.name, words, named - flags)
    for words, _, args, cfg in _documented_commands(doc):
        if hasattr(args, "run"):
            assert args.run in written, f"{doc.name}: sphks {' '.join(words)} reads a file " \
                                        "no earlier command writes"
        outputs = _outputs(args, cfg, sweeps)
        written.update(outputs)
        if args.command == "sweep":
            sweeps.add(outputs[0])


def _claimed_names(doc: Path) -> set[str]:
    """The output file names ``doc`` quotes (in backticks, and in its command lines'
    comments), braces expanded: ``quick.{h5,csv}`` is quick.h5 and quick.csv."""
    text = FENCE.sub("", doc.read_text())
    quoted = re.findall(r"`([^`/\s]+)`", text)
    quoted += [c for _, comments in _command_lines(doc) for c in comments]
    names = set()
    for snippet in quoted:
        for name in OUTPUT_NAME.findall(snippet):
            if "{" in name:
                head, options = name.split("{")
                names |= {head + o for o in options.rstrip("}").split(",")}
            else:
                names.add(name)
    return {n for n in names if not (ROOT / n).exists() and n not in ("README.md",)}


@pytest.mark.parametrize("doc", TESTED, ids=lambda d: d.name)
def test_every_output_file_the_text_names_is_one_its_commands_write(doc):
    written, sweeps = set(), set()
    for _, _, args, cfg in _documented_commands(doc):
        outputs = _outputs(args, cfg, sweeps)
        written.update(outputs)
        if args.command == "sweep":
            sweeps.add(outputs[0])
    claimed = _claimed_names(doc)
    assert claimed, doc
    assert claimed <= written, f"{doc.name} names {sorted(claimed - written)}, which none " \
                               f"of its commands writes ({sorted(written)})"


def _set_pairs(text: str) -> list[list[str]]:
    """The ``--set`` overrides of each inline-code span of ``text`` that holds one."""
    import shlex

    spans = []
    prose = FENCE.sub("", text)   # the code blocks' overrides are their command lines'
    for span in re.findall(r"`([^`]*--set [^`]*)`", prose):
        words = shlex.split(span)
        spans.append([words[k + 1] for k, w in enumerate(words) if w == "--set"])
    return spans


def test_the_tutorials_validate_lines_print_what_it_quotes(capsys):
    """``sphks validate`` run now (the case built, nothing run) prints what the tutorial
    quotes after each of its validate lines: the particle counts, dt and c0, up to the
    "; ..." the tutorial leaves out, or the config error word for word."""
    from sphks.cli import main

    doc = ROOT / "docs" / "tutorial.md"
    checked = 0
    for words, comments, args, _ in _documented_commands(doc):
        if args.command != "validate":
            continue
        quoted = next(c for c in comments if c)
        code = main([words[0], str(ROOT / args.config), *words[2:]])
        printed = capsys.readouterr()
        if quoted.startswith("sphks: config error:"):
            assert code == 2 and printed.err.strip() == quoted
        else:
            assert code == 0
            shown = printed.out.strip().replace(str(ROOT) + "/", "")
            assert quoted.endswith("; ...)")
            assert shown.startswith(quoted.removesuffix(" ...)")), (shown, quoted)
        checked += 1
    assert checked == 2


def test_every_quoted_override_names_a_key_and_a_value_the_command_accepts():
    """Each ``--set SECTION.KEY=VALUE`` of the texts (command lines and inline code) loads
    with the config of its text's calibrate line, and passes the checks ``sphks
    calibrate`` makes before it runs (``job.checked_settings``, ``checked_cells``), except
    where the text quotes the error it gives."""
    checked = 0
    for doc in TESTED:
        commands = _documented_commands(doc)
        config = next(str(ROOT / a.config) for _, _, a, _ in commands
                      if a.command == "calibrate")
        spans = _set_pairs(doc.read_text())
        spans += [[w for k, w in enumerate(words) if k and words[k - 1] == "--set"]
                  for words, comments, _, _ in commands
                  if "--set" in words and not any("config error" in c for c in comments)]
        checked += _check_overrides(doc, config, [s for s in spans if s])
    assert checked >= 2


def _check_overrides(doc: Path, config: str, spans: list[list[str]]) -> int:
    from sphks.calibration.job import checked_cells, checked_settings
    from sphks.config import ConfigError, load

    for overrides in spans:
        cfg, _ = load(config, overrides)   # ConfigError: an unknown key or a refused value
        try:
            checked_cells(*checked_settings(config, overrides, cfg))
        except ConfigError as err:
            pytest.fail(f"{doc.name}: --set {' --set '.join(overrides)}: {err}")
    return len(spans)


def _python_names(body: str):
    """(modules and names imported, ``sphks.<name>`` attributes, calls: (callee, keyword
    names)) of a Python snippet."""
    import ast

    tree = ast.parse(body)
    imported, attributes, calls = [], [], []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            imported += [(node.module, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            imported += [(a.name, None) for a in node.names]
        elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
              and node.value.id == "sphks"):
            attributes.append(node.attr)
        if isinstance(node, ast.Call):
            callee = (node.func.attr if isinstance(node.func, ast.Attribute) and
                      isinstance(node.func.value, ast.Name) and node.func.value.id == "sphks"
                      else node.func.id if isinstance(node.func, ast.Name) else None)
            if callee:
                calls.append((callee, [k.arg for k in node.keywords if k.arg]))
    return imported, attributes, calls


@pytest.mark.parametrize("doc", TESTED, ids=lambda d: d.name)
def test_the_python_snippets_use_names_and_keywords_that_exist(doc):
    """Every import, ``sphks.<name>`` and keyword argument of the text's Python snippets
    exists: the names resolve and each keyword is one the function takes."""
    import importlib
    import inspect

    import sphks

    blocks = _blocks(doc, ("python",))
    assert blocks, doc
    for body in blocks:
        imported, attributes, calls = _python_names(body)
        known = {"sphks": sphks}
        for module, name in imported:
            target = importlib.import_module(module)
            if name is not None:
                assert hasattr(target, name), f"{doc.name}: from {module} import {name}"
                known[name] = getattr(target, name)
        for name in attributes:
            assert hasattr(sphks, name), f"{doc.name}: sphks.{name}"
            known.setdefault(name, getattr(sphks, name))
        for callee, keywords in calls:
            function = known.get(callee)
            if function is None or not callable(function):
                continue
            parameters = inspect.signature(function).parameters
            if any(p.kind is p.VAR_KEYWORD for p in parameters.values()):
                continue
            unknown = set(keywords) - set(parameters)
            assert not unknown, f"{doc.name}: {callee}({', '.join(sorted(unknown))}=...)"


def test_the_help_names_every_sweep_list_and_both_calibration_controls():
    from sphks.sweep import SWEEP_KEYS

    sweep = _subparser("sweep").format_help()
    for key in (*SWEEP_KEYS, "layout", "initial_velocity"):
        assert key in sweep, key
    calibrate = " ".join(_subparser("calibrate").format_help().split())
    assert "the log-law wall's k_s" in calibrate and "elevation e and spacing s" in calibrate
    analyze = " ".join(_subparser("analyze").format_help().split())
    assert "default volume, as calibration.depth" in analyze


def test_the_quick_calibrations_cost_is_one_figure():
    """The README, the tutorial and configs/quick.toml quote the same measured time of
    ``sphks calibrate configs/quick.toml``, with the commit it was measured at."""
    quoted = {}
    for path in (*TESTED, ROOT / "configs" / "quick.toml"):
        text = " ".join(path.read_text().replace("#", " ").split())
        quoted[path.name] = re.findall(
            r"(\d+ min on 2 idle (?:CPU )?cores)[^.]*?(\b[0-9a-f]{7}\b)", text)
    figures = {name: {(m.replace("CPU ", ""), c) for m, c in found}
               for name, found in quoted.items()}
    assert all(figures.values()), quoted
    assert len(set.union(*figures.values())) == 1, figures
