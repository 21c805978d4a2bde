from hwm.cli import main


def test_help_lists_commands(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    for cmd in ("tasks", "plan", "check", "random"):
        assert cmd in out


def test_plan_prints_a_valid_five_step_plan(capsys):
    assert main(["plan", "--task", "loho/t1"]) == 0
    out = capsys.readouterr().out
    assert "5 steps (optimal)" in out and "symbolic check: valid" in out
    assert "X5 (closed drawer_1)" in out


def test_check_reports_failing_step(capsys):
    rc = main(["check", "--task", "loho/t1", "--plan", "(pick butter_1 table) (pick butter_2 table)"])
    assert rc == 1
    assert "step 2 (pick butter_2 table)" in capsys.readouterr().out


def test_bad_input_is_an_error_not_a_traceback(capsys):
    assert main(["plan", "--task", "loho/t9"]) == 2
    assert "unknown task" in capsys.readouterr().err
    assert main(["check", "--task", "loho/t1", "--plan", "(pick buter_1 table)"]) == 2
    assert "did you mean 'butter_1'" in capsys.readouterr().err
