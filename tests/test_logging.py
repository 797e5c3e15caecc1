"""uwpose's messages: the "uwpose" logger, -q / -v / UWPOSE_LOG_LEVEL on the console, the
run log of a Hydra app, and the progress bars (ingest, evaluate) by one rule."""

from __future__ import annotations

import argparse
import io
import logging
import sys
from pathlib import Path

import pytest

from test_evaluate import setup  # noqa: F401 - the module fixture: a tiny checkpoint
from test_ingest import one_bag, simple_spec
from uwpose import cli, log, report


class Terminal(io.StringIO):
    """A stderr that says it is a terminal, so that tqdm's ``disable=None`` draws."""

    def isatty(self) -> bool:
        return True


def _report_argv(tmp_path: Path) -> tuple[list[str], Path, Path]:
    """`uwpose report` over one unreadable metrics.json: an info line and a warning."""
    metrics = tmp_path / "eval" / "posenet_googlenet-tank1" / "metrics.json"
    metrics.parent.mkdir(parents=True)
    metrics.write_text("{")
    out = tmp_path / "results.md"
    argv = ["report", "--eval-dir", str(tmp_path / "eval"), "--normalised-dir", str(tmp_path)]
    argv += ["--out", str(out), "--datasets", "tank1", "--models", "posenet_googlenet"]
    return argv, out, metrics


def test_messages_go_through_the_uwpose_logger(tmp_path: Path, caplog) -> None:
    argv, out, metrics = _report_argv(tmp_path)
    parser = argparse.ArgumentParser()
    report.register(parser.add_subparsers())
    args = parser.parse_args(argv)
    with caplog.at_level(logging.INFO, logger="uwpose"):
        assert args.func(args) == 0
    ours = [(r.name, r.levelno, r.getMessage()) for r in caplog.records if r.name != "root"]
    assert ours[0] == ("uwpose.report", logging.INFO, f"wrote {out}: 0 of 1 cells")
    assert ours[1][:2] == ("uwpose.report", logging.WARNING)
    assert ours[1][2].startswith(f"{metrics}: unreadable")
    assert len(ours) == 2


@pytest.mark.parametrize(
    ("flags", "env", "shown"),
    [
        ([], None, ["wrote", "WARNING"]),
        (["-q"], None, ["WARNING"]),  # a warning still shows
        (["--quiet"], "DEBUG", ["WARNING"]),  # a flag wins over the variable
        (["-v"], None, ["DEBUG", "wrote", "WARNING"]),
        ([], "warning", ["WARNING"]),
        ([], "DEBUG", ["DEBUG", "wrote", "WARNING"]),
    ],
)
def test_the_console_shows_the_chosen_level_on_stderr(
    flags, env, shown, tmp_path: Path, monkeypatch, capsys
) -> None:
    if env is not None:
        monkeypatch.setenv(log.LEVEL_ENV, env)
    argv, out, metrics = _report_argv(tmp_path)
    assert cli.main([*flags, *argv]) == 0
    printed = capsys.readouterr()
    assert printed.out == ""  # stdout is for what a verb was asked for (compare's table)
    lines = printed.err.splitlines()
    assert [line.split(":")[0].split()[0] for line in lines] == shown
    expected = {
        "DEBUG": f"DEBUG: uwpose {cli.__version__} ({Path(cli.__file__).parent}): report",
        "wrote": f"wrote {out}: 0 of 1 cells",
        "WARNING": f"WARNING: {metrics}: unreadable",
    }
    for line, kind in zip(lines, shown, strict=True):
        assert line.startswith(expected[kind])
    # The verb's logging is undone: a second verb in this process starts afresh.
    assert logging.getLogger("uwpose").handlers == []
    assert logging.getLogger("uwpose").level == logging.NOTSET


def test_a_bad_log_level_is_a_one_line_input_error(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setenv(log.LEVEL_ENV, "loud")
    assert cli.main(_report_argv(tmp_path)[0]) == 2
    assert capsys.readouterr().err == (
        "uwpose report: error: environment variable UWPOSE_LOG_LEVEL: expected one of DEBUG, "
        "INFO, WARNING, ERROR, got 'loud'\n"
    )


def test_help_says_the_flags_go_before_the_verb(capsys) -> None:
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "-q, --quiet warnings and errors only, no progress bars" in text
    assert "-v, --verbose debug messages too" in text
    assert "-q and -v go before the verb (`uwpose -q train ...`)" in text


def test_one_rule_for_every_bar(monkeypatch) -> None:
    monkeypatch.setattr(sys, "stderr", Terminal())
    for level, drawn in ((logging.DEBUG, True), (logging.INFO, True), (logging.WARNING, False)):
        with log.configured(level), log.progress(range(3)) as bar:
            assert bar.disable is not drawn
    with log.configured(logging.INFO), log.progress(range(3), enabled=False) as bar:
        assert bar.disable  # the caller's own switch (predict's)
    monkeypatch.setattr(sys, "stderr", io.StringIO())  # a DVC or CI log: no bars
    with log.configured(logging.INFO), log.progress(range(3)) as bar:
        assert bar.disable


# --- the verbs' bars and the Hydra run log ---------------------------------------------


def _ingest_argv(tmp_path: Path) -> list[str]:
    one_bag(tmp_path / "raw", simple_spec(6))
    bag = tmp_path / "raw" / "bags" / "train"
    return ["ingest", str(bag), "--out", str(tmp_path / "ds"), "--format", "rosbag",
            "--set", "sync.method=nearest"]  # fmt: skip


def test_ingest_draws_a_bar_per_sequence_on_a_terminal_only(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    argv = _ingest_argv(tmp_path)
    assert cli.main(argv) == 0  # stderr is no terminal here: the summary, no bar
    err = capsys.readouterr().err
    assert "ingested 1 sequence(s) (rosbag)" in err and "ingest train" not in err
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    assert cli.main(argv) == 0
    assert "ingest train: 100%" in terminal.getvalue()  # the bag's image count is its total
    quiet = Terminal()
    monkeypatch.setattr(sys, "stderr", quiet)
    assert cli.main(["-q", *argv]) == 0
    # No bar, no summary; this bag's one pass gives no val rows, and that warning shows.
    assert [line.split(":")[0] for line in quiet.getvalue().splitlines()] == ["WARNING"]


def _evaluate_argv(setup: dict, folder: Path) -> list[str]:  # noqa: F811
    return [
        "evaluate",
        f"checkpoint={setup['checkpoint']}",
        f"out_dir={folder / 'eval'}",
        "data.name=toy",
        f"data.root={setup['normalised']}",
        "data.batch_size=4",
        "plots.dpi=30",
        "baselines.enabled=false",
        "mlflow.enabled=false",
        f"hydra.run.dir={folder / 'hydra'}",
    ]


SUMMARY = "posenet_resnet18 on toy/test (n=7): position mean"


def test_evaluate_logs_into_its_run_folder_and_draws_a_bar_unless_quiet(
    setup,  # noqa: F811
    tmp_path: Path,
    monkeypatch,
    capsys,
) -> None:
    monkeypatch.setattr("sys.argv", ["uwpose"])  # cli.main rewrites it for Hydra
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    assert cli.main(_evaluate_argv(setup, tmp_path / "loud")) == 0
    assert "evaluate test: 100%" in terminal.getvalue()
    assert "2/2" in terminal.getvalue()  # 7 images in batches of 4
    assert SUMMARY in capsys.readouterr().out  # Hydra's console
    run_log = tmp_path / "loud" / "hydra" / "evaluate.log"
    assert f"[uwpose.evaluate][INFO] - {SUMMARY}" in run_log.read_text()

    quiet = Terminal()
    monkeypatch.setattr(sys, "stderr", quiet)
    assert cli.main(["-q", *_evaluate_argv(setup, tmp_path / "quiet")]) == 0
    assert "evaluate test" not in quiet.getvalue()  # no bar
    assert SUMMARY not in capsys.readouterr().out + quiet.getvalue()  # warnings only
    run_log = tmp_path / "quiet" / "hydra" / "evaluate.log"
    assert f"[uwpose.evaluate][INFO] - {SUMMARY}" in run_log.read_text()  # the log keeps it
