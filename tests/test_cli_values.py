"""An option value of the wrong type, on any command: one `error:` line, exit 2, nothing
written (the command group's one rule, cli/main.py, not a check per option)."""

import pytest


@pytest.mark.parametrize("args, message", [
    (["run", "--seed", "x"], "--seed must be a whole number, got 'x'"),
    (["run", "--planning-steps", "2.5"], "--planning-steps must be a whole number, got '2.5'"),
    (["run", "--detect-prob", "high"], "--detect-prob must be a number, got 'high'"),
    (["sweep", "--out", "out", "--workers", "two"], "--workers must be a whole number, got 'two'"),
    (["sweep", "--out", "out", "--workers", "0"], "--workers must be greater than or equal to 1"),
    (["report", "runs", "--jobs", "1.5"], "--jobs must be a whole number, got '1.5'"),
])
def test_a_value_of_the_wrong_type_is_one_error_line(monkeypatch, cli, tmp_path, args, message):
    monkeypatch.chdir(tmp_path)
    code, err = cli(*args)
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_other_usage_errors_keep_typers_usage_text(cli, tmp_path):
    code, err = cli("sweep")  # a missing option: typer's usage and hint
    assert code == 2
    assert any("Missing option '--out'" in line for line in err)
    assert any("activescout sweep --help" in line for line in err)
