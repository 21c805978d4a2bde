"""Which LIBERO tasks the shipped logical world model plans, and the words it lacks (symbolic; no LIBERO install)."""

from hwm.evaluation.lwm_libero import main, out_of_vocabulary
from hwm.models.lwm.tokenizer_lwm import load_tokenizer

MODEL = "checkpoints/tiny/lwm"


def test_words_outside_the_vocabulary_are_named():
    tok = load_tokenizer(MODEL)
    assert out_of_vocabulary(tok, ["butter_1", "basket_1", "(pick"]) == []
    assert out_of_vocabulary(tok, ["moka_pot_1", "butter_1", "(turn-on"]) == ["moka_pot_1", "(turn-on"]


def test_the_table_says_which_tasks_plan(capsys):
    assert main(["--model", MODEL, "--tasks", "libero-10", "--only", "libero-10/t1,libero-10/t3"]) == 0
    rows = {line.split("|")[1].strip(): line for line in capsys.readouterr().out.splitlines()
            if line.startswith("| libero-10/")}
    assert set(rows) == {"libero-10/t1", "libero-10/t3"}
    assert "| valid | 4 / 4 |" in rows["libero-10/t1"]  # every word known: planned, optimal
    assert "| none |" in rows["libero-10/t3"] and "turn-on" in rows["libero-10/t3"] and "moka_pot_1" in rows[
        "libero-10/t3"]
