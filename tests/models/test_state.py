import numpy as np
import pytest
import torch

from hwm.models.io import CheckpointError
from hwm.models.state.atoms import candidate_atoms, global_atoms, structured_decode
from hwm.models.state.configuration_state import preset
from hwm.models.state.modeling_state import StateClassifier
from hwm.models.state.vlm_state import OneShotExample, VlmStateEstimator, build_messages, parse_answer


def test_loho_scenes_are_in_the_label_space():
    for t in ("loho/t1", "loho/t2", "loho/t3", "loho/t4", "loho/t5"):
        cands = candidate_atoms(t)
        assert set(cands) <= set(global_atoms())
        assert "(handempty)" in cands
    assert "(in butter_1 drawer_1)" in candidate_atoms("loho/t1")
    assert "(in butter_1 basket_1)" in candidate_atoms("loho/t2")


def test_structured_decoding_is_consistent():
    cands = candidate_atoms("loho/t1")
    probs = dict.fromkeys(cands, 0.1)
    probs |= {"(on butter_1 table)": 0.4, "(in butter_1 drawer_1)": 0.45, "(open drawer_1)": 0.9,
              "(closed drawer_1)": 0.6, "(grasped chocolate_pudding_1)": 0.7, "(handempty)": 0.8}
    state = structured_decode(probs, cands)
    assert "(in butter_1 drawer_1)" in state and "(on butter_1 table)" not in state  # one place per object
    assert "(open drawer_1)" in state and "(closed drawer_1)" not in state
    assert "(handempty)" not in state  # something is grasped
    basket = candidate_atoms("loho/t2")
    assert not any(a.startswith(("(open", "(closed")) for a in structured_decode(dict.fromkeys(basket, 0.2), basket))


def test_classifier_shapes_and_candidates():
    clf = StateClassifier(preset("micro"), feature_dim=32, feature_tokens=16).eval()
    logits = clf(torch.randn(3, 2, 16, 32), torch.randn(3, 5))
    assert logits.shape == (3, len(global_atoms()))
    cands = candidate_atoms("loho/t4")
    est = clf.estimate_tokens({c: torch.randn(16, 32) for c in clf.cfg.cameras}, np.zeros(5), cands)
    assert set(est.probs) == set(cands) and set(est.atoms) <= set(cands)
    with pytest.raises(ValueError, match="label space"):
        clf.candidate_mask(["(on spaceship_1 table)"])


def test_the_libero_symbols_cover_every_libero_task_and_keep_the_built_in_ones(tmp_path):
    from hwm.errors import HwmError
    from hwm.models.vwm.text_vwm import symbol_vocabulary
    from hwm.sim.backends import get_backend

    libero = get_backend("libero").list_tasks()
    assert len(libero) == 15
    outside = [a for t in libero for a in candidate_atoms(t) if a not in set(global_atoms())]
    assert "(turned-on flat_stove_1)" in outside  # LIBERO's atoms are not the built-in label space ...
    assert not [a for t in libero for a in candidate_atoms(t) if a not in set(global_atoms("libero"))]  # ... here
    assert set(global_atoms()) <= set(global_atoms("libero"))
    words = symbol_vocabulary("libero")
    assert set(symbol_vocabulary()) <= set(words) and {"moka_pot_1", "turn-on", "turned-on"} <= set(words)
    clf = StateClassifier(preset("micro", state_dim=8, symbols="libero"), feature_dim=32, feature_tokens=16).eval()
    est = clf.estimate_tokens({c: torch.randn(16, 32) for c in clf.cfg.cameras}, np.zeros(8),
                              candidate_atoms("libero-10/t3"))
    assert set(est.atoms) <= set(candidate_atoms("libero-10/t3"))
    clf.save(tmp_path / "m")
    assert StateClassifier.load(tmp_path / "m").atoms == clf.atoms
    with pytest.raises(HwmError, match="symbols must be one of builtin, libero, got 'isaac'"):
        preset("micro", symbols="isaac")


def test_checkpoint_round_trip_and_errors(tmp_path):
    clf = StateClassifier(preset("micro"), feature_dim=32, feature_tokens=16)
    clf.save(tmp_path / "m")
    again = StateClassifier.load(tmp_path / "m")
    x, q = torch.randn(2, 2, 16, 32), torch.randn(2, 5)
    assert torch.allclose(clf.eval()(x, q), again(x, q))
    with pytest.raises(CheckpointError, match="no state estimator"):
        StateClassifier.load(tmp_path / "nope")
    (tmp_path / "m/model.safetensors").unlink()
    with pytest.raises(CheckpointError, match="missing"):
        StateClassifier.load(tmp_path / "m")


def test_vlm_prompt_and_answer_parsing(tmp_path):
    cands = candidate_atoms("loho/t2")
    ex = OneShotExample(np.zeros((8, 8, 3), np.uint8), "(handempty) (on butter_1 table)")
    msgs = build_messages(cands, ex)
    assert [m["role"] for m in msgs] == ["user", "assistant", "user"]
    assert msgs[1]["content"][0]["text"] == ex.state
    assert sum(c["type"] == "image" for m in msgs for c in m["content"]) == 2
    assert "(in butter_1 basket_1)" in msgs[0]["content"][0]["text"]
    assert len(build_messages(cands, None)) == 1
    ans = "True: (handempty) (on Butter_1 table), (in tomato_sauce_1 basket_1) (on rocket_1 moon)"
    assert parse_answer(ans, cands) == ["(handempty)", "(in tomato_sauce_1 basket_1)", "(on butter_1 table)"]
    with pytest.raises(CheckpointError, match="no vision-language model"):
        VlmStateEstimator(tmp_path / "qwen")


def test_every_config_field_is_documented():
    from hwm.configs import undocumented
    from hwm.models.state.configuration_state import CLASSES

    for cls in CLASSES.values():
        assert undocumented(cls) == [], cls.__name__


def test_a_format_1_state_estimator_still_loads(tmp_path):
    import json

    clf = StateClassifier(preset("micro"), feature_dim=32, feature_tokens=16).eval()
    clf.save(tmp_path / "m")
    flat = {"type": "state_estimator", "format_version": 1, "backbone": "tiny", "pretrained_path": None,
            "encoder_path": "runs/encoder/tiny/model", "cameras": list(clf.cfg.cameras), "feature_dim": 32,
            "feature_tokens": 16, "state_dim": 5, "hidden_size": 32, "num_layers": 1, "num_heads": 2, "dropout": 0.1,
            "steps": 40, "batch_size": 8, "lr": 1e-3, "warmup_steps": 2, "frame_stride": 2, "seed": 0,
            "max_new_tokens": 128}
    (tmp_path / "m/config.json").write_text(json.dumps(flat))
    old = StateClassifier.load(tmp_path / "m")
    assert (old.feature_dim, old.feature_tokens, old.training_cfg.steps) == (32, 16, 40)
    x, q = torch.randn(2, 2, 16, 32), torch.randn(2, 5)
    assert torch.equal(clf(x, q), old(x, q))
