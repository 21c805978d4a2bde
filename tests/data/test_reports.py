"""Dataset folders never lose data to a bad command: annotation reports merge per episode and refuse an empty
selection, inspect names a bad file or field in one line, and generation with other settings is refused (or,
with force_new, moves the old dataset aside)."""

import json
import shutil

import pyarrow.parquet as pq
import pytest

from hwm.data.generate import GenerateJob, annotate, generate
from hwm.data.inspect import inspect_dataset
from hwm.data.lerobot_format import DatasetError
from hwm.data.report import REPORT
from hwm.errors import HwmError


@pytest.fixture(scope="module")
def annotated(tmp_path_factory):
    out = tmp_path_factory.mktemp("reports") / "ds"
    job = GenerateJob(out=str(out), tasks=["short/butter_in_basket"], episodes=2, seed_start=9_000_000,
                      image_size=32, imperfect=0.0)
    generate(job, workers=1)
    annotate(out)
    return out, job


@pytest.fixture
def copy(annotated, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(annotated[0], root)
    return root


def _one_line(err) -> str:
    text = str(err.value)
    assert "\n" not in text, text
    return text


def test_an_empty_selection_is_refused_and_the_report_stays(copy):
    before = (copy / REPORT).read_text()
    with pytest.raises(DatasetError, match="selection is empty"):
        annotate(copy, [])
    assert (copy / REPORT).read_text() == before
    assert "100.00% of" in inspect_dataset(copy, 0, copy / "sheet.png")


def test_a_partial_annotation_merges_into_the_report_per_episode(copy):
    full = json.loads((copy / REPORT).read_text())
    assert sorted(full["per_episode"]) == ["0", "1"] and full["episodes"] == 2
    part = annotate(copy, [1])
    assert part["frames"] == full["frames"] and sorted(part["per_episode"]) == ["0", "1"]  # nothing lost
    old = {k: v for k, v in full.items() if k != "per_episode"}  # a report from before per-episode results
    (copy / REPORT).write_text(json.dumps(old))
    with pytest.raises(DatasetError, match="annotate every episode"):
        annotate(copy, [0])
    assert json.loads((copy / REPORT).read_text()) == old


def test_inspect_refuses_a_malformed_report_in_one_line(copy):
    (copy / REPORT).write_text(json.dumps({"episodes": 0, "frames": 0, "agreement": "all", "disagreements": []}))
    with pytest.raises(DatasetError) as err:
        inspect_dataset(copy, 0, copy / "sheet.png")
    assert "annotation_report.json: not an annotation report: 'agreement'" in _one_line(err)
    (copy / REPORT).write_text(json.dumps({"episodes": 0, "frames": 0, "agreement": None, "disagreements": []}))
    assert "no recorded labels compared" in inspect_dataset(copy, 0, copy / "sheet.png")  # an empty one: no crash


@pytest.mark.parametrize("damage", ["cut", "rows"])
def test_inspect_on_a_truncated_data_file_is_one_line_naming_it(copy, damage):
    path = copy / "data/chunk-000/file-001.parquet"
    if damage == "cut":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    else:
        pq.write_table(pq.read_table(path).slice(0, 5), path)
    with pytest.raises(DatasetError) as err:
        inspect_dataset(copy, 0, copy / "sheet.png")
    assert "file-001.parquet (episode 1)" in _one_line(err)


def test_info_json_is_typed_and_its_totals_are_checked(copy):
    info_path = copy / "meta/info.json"
    info = json.loads(info_path.read_text())
    info_path.write_text(json.dumps({**info, "fps": "fast"}))
    with pytest.raises(DatasetError) as err:
        inspect_dataset(copy, 0, copy / "sheet.png")
    assert "info.json: field 'fps' must be a positive integer" in _one_line(err) and '"fast"' in str(err.value)
    info_path.write_text(json.dumps({**info, "total_frames": info["total_frames"] + 7}))
    text = inspect_dataset(copy, 0, copy / "sheet.png")
    assert f"total_frames is {info['total_frames'] + 7}, the episodes hold {info['total_frames']} frames" in text
    assert f"frames {info['total_frames']}," in text  # the summary counts the data, not the claim


def test_inspect_of_an_episode_the_dataset_lacks_is_one_line(copy):
    with pytest.raises(DatasetError) as err:
        inspect_dataset(copy, 99)
    assert "has no episode 99 (it has 2: 0..1)" in _one_line(err)
    assert not list(copy.glob("contact_sheet_*"))


def test_generation_with_other_settings_names_the_difference_and_force_new_moves_the_old_dataset(copy, annotated):
    job = GenerateJob(**{**annotated[1].__dict__, "out": str(copy)})
    with pytest.raises(HwmError) as err:
        generate(GenerateJob(**{**job.__dict__, "imperfect": 0.5}), workers=1)
    assert f"imperfect: 0.0 in {copy / 'run.json'}, 0.5 now" in _one_line(err)
    assert generate(job, workers=1)["generation"]["episodes_this_run"] == 0  # the same settings resume
    info = generate(GenerateJob(**{**job.__dict__, "episodes": 1}), workers=1, force_new=True)
    assert info["total_episodes"] == 1
    (old,) = copy.glob("replaced-*")
    assert json.loads((old / "meta/info.json").read_text())["total_episodes"] == 2 and (old / REPORT).is_file()
    assert not (copy / REPORT).exists()  # the report belonged to the old dataset


def test_ctrl_c_during_annotation_keeps_the_episodes_replayed_so_far(copy, monkeypatch, capsys):
    from hwm.data.lerobot_format import DatasetReader
    from hwm.parallel import Interrupted

    (copy / REPORT).unlink()
    column = DatasetReader.column

    def ctrl_c_at_episode_1(self, episode, key):
        if episode == 1:
            raise KeyboardInterrupt
        return column(self, episode, key)

    monkeypatch.setattr(DatasetReader, "column", ctrl_c_at_episode_1)
    with pytest.raises(Interrupted):
        annotate(copy)
    assert "interrupted after 1 of 2 episodes" in capsys.readouterr().err
    assert sorted(json.loads((copy / REPORT).read_text())["per_episode"]) == ["0"]
