"""Rollout videos and the ``hwm sim`` command."""

import argparse
import contextlib

import numpy as np

from hwm.cli.sim import register
from hwm.data.video import read_video
from hwm.seeds import TEST
from hwm.sim.video import VideoWriter


def test_video_frames_are_side_by_side_with_a_text_band(tmp_path):
    path = tmp_path / "v.mp4"
    a = np.full((32, 32, 3), 200, np.uint8)
    b = np.zeros((32, 32, 3), np.uint8)
    with VideoWriter(path, scale=2) as w:
        frame = w.compose([a, b], "t=0 (pick butter_1 table)")
        for _ in range(5):
            w.add([a, b], "t=0 (pick butter_1 table)")
    video = read_video(path)
    assert video.shape[0] == 5 and video.shape[1:] == frame.shape
    assert frame.shape[1] == 128 and frame.shape[0] > 64  # 2 x 32 px wide each, plus text
    band = frame[64:]
    assert band.max() > 200  # text pixels are drawn


def _parser():
    ap = argparse.ArgumentParser(prog="hwm")
    register(ap.add_subparsers(dest="command"))
    return ap


def test_cli_runs_the_expert_and_writes_a_video(tmp_path, capsys):
    out = tmp_path / "out.mp4"
    args = _parser().parse_args(["sim", "--task", "short/pick_tomato_sauce", "--expert",
                                 "--video", str(out), "--seed", str(TEST.start),
                                 "--image-size", "32"])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "step 1/1 (pick tomato_sauce_1 table): ok" in text and "success" in text
    assert read_video(out).shape[0] > 20


def test_cli_help_and_random_actions(capsys):
    ap = _parser()
    with contextlib.suppress(SystemExit):
        ap.parse_args(["sim", "--help"])
    assert "--expert" in capsys.readouterr().out
    args = ap.parse_args(["sim", "--task", "loho/t2", "--steps", "5", "--seed", str(TEST.start)])
    assert args.func(args) == 0
    assert "after 5 random steps" in capsys.readouterr().out
