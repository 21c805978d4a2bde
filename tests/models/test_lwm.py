import itertools
import json
import random

import pytest
import torch

from hwm.configs import undocumented
from hwm.data.traces import traces_for_plan, write_jsonl
from hwm.errors import HwmError
from hwm.logic import check_plan, plan
from hwm.models.io import CheckpointError
from hwm.models.lwm.configuration_lwm import CLASSES, config_parts, preset
from hwm.models.lwm.modeling_lwm import LogicalWorldModel
from hwm.models.lwm.search_lwm import SearchConfig, parse_proposal, plan_with_lwm
from hwm.models.lwm.tokenizer_lwm import split_word, train_tokenizer
from hwm.tasks import load_task, random_problem
from hwm.training.lwm import train_lwm


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("lwm")
    records = []
    for seed in range(9_000_400, 9_000_412):
        g = random_problem(seed, 2, 4)
        records += traces_for_plan(g.spec.problem(), g.solution.actions, random.Random(seed))
    write_jsonl(records, root / "traces" / "t.jsonl")
    parts = config_parts("micro", steps=40, lr=3e-3)
    path = train_lwm(parts["model"], parts["training"], root / "traces", root / "run", checkpoint_every=20)
    return root, path


def test_tokenizer_round_trips_canonical_text():
    text = ("<state> (handempty) (in cream_cheese_12 drawer_1) (on butter_1 cabinet_top_1) <propose> "
            "action: (put-in butter_1 basket_2) | because: (grasped butter_1) (not (closed basket_2)) | "
            "left: 3 | progress: 1/3 1. pick up the butter 1 from the table.")
    tok = train_tokenizer([text])
    ids = tok(text, add_special_tokens=False)["input_ids"]
    assert tok.unk_token_id not in ids
    assert tok.decode(ids) == text
    assert split_word("(on") == ["(on"] and split_word("butter_1)") == ["butter", "##_1", "##)"]


def test_training_lowers_the_loss_and_saves_a_loadable_model(trained):
    root, path = trained
    history = [json.loads(line) for line in (root / "run" / "metrics.jsonl").open()]
    assert history[-1]["loss"] < history[0]["loss"] * 0.8
    assert (root / "run" / "curve.png").is_file()
    model = LogicalWorldModel.load(path)
    saved = json.loads((path / "config.json").read_text())
    assert model.cfg.hidden_size == 48 and len(model.tokenizer) == saved["derived"]["vocab_size"]
    assert saved["training"]["steps"] == 40 and model.training_cfg.lr == 3e-3


def test_the_model_reads_the_missing_line_it_was_trained_with(trained):
    from hwm.data.traces import search_prompt, with_missing

    _, path = trained
    model = LogicalWorldModel.load(path)
    problem = load_task("loho/t2").problem()
    prompt = search_prompt(problem, problem.init)
    ids = model.prompt_ids(prompt)
    assert model.cfg.prompt_missing and ids == model.prompt_ids(with_missing(prompt))
    assert model.tokenizer.unk_token_id not in ids
    model.cfg.prompt_missing = False  # a checkpoint from before the line: the prompt as written
    assert len(model.prompt_ids(prompt)) < len(ids)


def test_resume_continues_from_the_checkpoint(trained):
    root, _ = trained
    parts = config_parts("micro", steps=50, lr=3e-3)
    train_lwm(parts["model"], parts["training"], root / "traces", root / "run", checkpoint_every=20)
    steps = [json.loads(line)["step"] for line in (root / "run" / "metrics.jsonl").open()]
    assert steps[-1] == 50 and steps.count(10) == 1  # the first 40 steps were not redone


def test_search_returns_a_parseable_plan_and_never_crashes(trained):
    _, path = trained
    model = LogicalWorldModel.load(path)
    problem = load_task("short/butter_in_basket").problem()
    for cfg in (SearchConfig(max_steps=3), SearchConfig.greedy(), SearchConfig(max_steps=3, verifier=True)):
        cfg.max_steps = 3
        result = plan_with_lwm(model, problem, cfg=cfg)
        assert result.proposals > 0 and len(result.states) == len(result.actions) + 1
        check_plan(problem, result.actions)  # every returned action parsed into a ground action


def test_malformed_generations_are_rejected_with_reasons():
    problem = load_task("loho/t1").problem()
    good = "action: (pick butter_1 table) | because: (handempty) | add: (grasped butter_1) | del: (handempty)"
    action, add, _ = parse_proposal(good, problem)
    assert action.name == "pick" and len(add) == 1
    for bad in ("", "action (pick butter_1 table)", "action: (pick butter_9 table) | add: (none) | del: (none)",
                "action: (pick butter_1 table) | add: (grasped butter_1", "because: x | add: (none) | del: (none)"):
        with pytest.raises(HwmError):
            parse_proposal(bad, problem)


def test_loading_a_broken_checkpoint_names_the_problem(trained, tmp_path):
    _, path = trained
    import shutil

    broken = tmp_path / "m"
    shutil.copytree(path, broken)
    cfg = json.loads((broken / "config.json").read_text())
    cfg["model"]["hidden_size"] = 64
    (broken / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="shape mismatch"):
        LogicalWorldModel.load(broken)
    (broken / "config.json").write_text(json.dumps({**cfg, "derived": {"vocab_size": 7}}))
    with pytest.raises(CheckpointError, match="config says 7"):
        LogicalWorldModel.load(broken)
    cfg["type"] = "vla"
    (broken / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="a 'vla' model, expected 'lwm'"):
        LogicalWorldModel.load(broken)
    with pytest.raises(CheckpointError, match="config.json is missing"):
        LogicalWorldModel.load(tmp_path / "nothing")


def test_paper_preset_needs_a_local_path():
    with pytest.raises(HwmError, match="unknown lwm preset"):
        preset("huge")
    parts = config_parts("paper", pretrained_path="/nonexistent/qwen3")
    cfg = parts["model"]
    assert cfg.lora_rank == 16 and parts["training"].lr == 1e-5 and parts["training"].steps == 10_000
    with pytest.raises(CheckpointError, match="nothing is downloaded"):
        LogicalWorldModel(cfg, train_tokenizer(["x"]))


def test_evaluation_runs_every_configuration_and_writes_a_report(trained, tmp_path):
    from hwm.evaluation.lwm import drop_atoms, eval_problems, evaluate, format_report

    _, path = trained
    results = evaluate(path, tmp_path, n_random=1, loho_seeds=1, dropouts=(0.2,), ablations=True, workers=1,
                       search_overrides={"max_steps": 1, "proposals": 2},
                       suites=("loho", "short-heldout", "random-10-20"))
    assert set(results) >= {"search", "greedy", "search-no-judge", "search+verifier", "search-ungrounded",
                            "search-best-first", "dropout-0.2", "classical-dropout-0.2"}
    assert results["search"]["loho"]["n"] == 5 and set(results["search"]["loho_per_task"]) == {
        f"loho/t{i}" for i in range(1, 6)}
    assert 0.0 <= results["classical-dropout-0.2"]["loho"]["success"] <= 1.0
    assert "| search | loho | 5 |" in format_report(results)
    assert (tmp_path / "lwm_eval.json").is_file()
    assert "loho-long" not in results["search"]
    with pytest.raises(HwmError, match="unknown suite"):
        evaluate(path, tmp_path, n_random=0, suites=("lohoo",))
    long = [ep for ep in eval_problems(0) if ep.suite == "loho-long"]
    assert len(long) == 8 and all(7 <= ep.optimal <= 10 for ep in long)
    state = load_task("loho/t1").problem().init
    assert len(drop_atoms(state, 0.5, 1)) == len(state) - 3 and drop_atoms(state, 0.5, 1) == drop_atoms(state, 0.5, 1)


class _OracleModel:
    """Stands in for a trained model: proposes planner steps (plus junk), judges by the planner."""

    def __init__(self, problem, junk: bool = False):
        self.problem, self.junk = problem, junk

    def generate(self, prompts, num_samples=1, **_):
        from hwm.data.traces import search_completion
        from hwm.logic import parse_state, plan

        out = []
        for prompt in prompts:
            state = parse_state(prompt.split("<state> ")[1].split("\n")[0])
            step = plan(self.problem, init=state).actions[0]
            good = search_completion(self.problem, step, step.apply(state)).split(" | missing")[0] + " | missing"
            texts = ["action: (fly butter_1) | add: (none) | del: (none)", "garbage", good][-num_samples:]
            out.append(texts if not self.junk else ["garbage"] * num_samples)
        return out

    def judge(self, prompts):
        from hwm.models.lwm.modeling_lwm import Judgement

        return [Judgement(0.9, "ok", 1, "ok") for _ in prompts]


def test_search_with_an_oracle_reaches_the_goal_and_survives_junk():
    problem = load_task("loho/t5").problem()
    result = plan_with_lwm(_OracleModel(problem), problem, cfg=SearchConfig(proposals=3))
    assert result.reached_goal and check_plan(problem, result.actions).ok and len(result.actions) == 7
    assert result.rejected == 2 * 7  # the two junk proposals per step were rejected, not fatal
    assert result.states[-1] == check_plan(problem, result.actions).states[-1]
    stuck = plan_with_lwm(_OracleModel(problem, junk=True), problem, cfg=SearchConfig(proposals=2))
    assert not stuck.reached_goal and "no usable proposal at step 1" in stuck.reason


def test_language_baseline_trains_and_is_scored_by_mapping_sentences(trained, tmp_path):
    from hwm.evaluation.lwm import evaluate_language
    from hwm.runtime.planners import LanguagePlanner

    root, _ = trained
    parts = config_parts("micro", steps=30, lr=3e-3, style="language")
    path = train_lwm(parts["model"], parts["training"], root / "traces", tmp_path / "lang", checkpoint_every=30)
    planner = LanguagePlanner(path, max_new_tokens=24)
    problem = load_task("short/alphabet_soup_in_basket").problem()
    out = planner.plan(problem, problem.init)
    assert len(out.actions) == len(out.texts)  # every sentence kept; unmapped ones are None
    # Its decoding never names another scene's object, word by word: "ketchup" and "bbq" are banned,
    # the words of the alphabet soup and the basket are not.
    vocab = {i: t for t, i in planner.model.tokenizer.get_vocab().items()}
    banned = {vocab[b[0]] for b in planner.model.absent_object_tokens(sorted(problem.objects))}
    assert {"ketchup", "bbq"} <= banned and not banned & {"alphabet", "soup", "basket", "1"}
    assert not set(planner.model.tokenizer.tokenize(out.info["raw"])) & banned
    res = evaluate_language(path, n_random=1, max_new_tokens=16)
    assert set(res) == {"loho", "loho-long", "short-heldout", "random-10-20"}
    assert all(0.0 <= v["success"] <= 1.0 for v in res.values())


def test_decoding_never_names_an_object_the_problem_lacks(trained):
    from hwm.data.traces import search_prompt

    _, path = trained
    problem = load_task("short/alphabet_soup_in_basket").problem()
    fast, slow = LogicalWorldModel.load(path), LogicalWorldModel.load(path)
    slow.inference.fast_decode = False
    banned = fast.absent_object_tokens(sorted(problem.objects))
    vocab = {i: t for t, i in fast.tokenizer.get_vocab().items()}
    classes = {vocab[b[0]] for b in banned if len(b) == 1}
    indices = {(vocab[b[0]], vocab[b[1]]) for b in banned if len(b) == 2}
    assert "alphabet_soup" not in classes and "basket" not in classes and "ketchup" in classes
    assert ("alphabet_soup", "##_2") in indices and ("alphabet_soup", "##_1") not in indices
    assert not any(head == "table" for head, _ in indices)
    for model in (fast, slow):
        outs = model.generate([search_prompt(problem, problem.init)], num_samples=16, temperature=1.5,
                              max_new_tokens=40, seed=0, bad_words_ids=banned)[0]
        for text in outs:
            words = model.tokenizer.tokenize(text)
            assert not set(words) & classes
            assert not set(itertools.pairwise(words)) & indices
    # Unconstrained, the same sampling does name absent indices: the ban is what removes them.
    free = [w for text in fast.generate([search_prompt(problem, problem.init)], num_samples=16, temperature=1.5,
                                        max_new_tokens=40, seed=0)[0] for w in [fast.tokenizer.tokenize(text)]]
    assert any(set(itertools.pairwise(w)) & indices for w in free)


def test_search_drops_proposals_that_return_to_a_visited_state():
    from hwm.data.traces import search_completion
    from hwm.models.lwm.search_lwm import Node, _collect

    problem = load_task("loho/t5").problem()
    step = next(a for a in problem.ground_actions() if a.applicable(problem.init))
    text = search_completion(problem, step, step.apply(problem.init)).split(" | missing")[0]
    root = Node(problem.init, states=[problem.init])
    for avoid, kept in ((True, 0), (False, 1)):
        children, effects = [], []
        n, rejected = _collect([[text, text]], [root], problem, SearchConfig(avoid_revisits=avoid),
                               {problem.init, step.apply(problem.init)}, children, effects)
        assert (n, rejected, len(children)) == (2, 0, kept)
    children, effects = [], []
    _collect([[text, text]], [root], problem, SearchConfig(), {problem.init}, children, effects)
    assert len(children) == 1 and children[0][3] == 2  # the duplicate became a vote


class _DeadEndModel(_OracleModel):
    """At the start, proposes a tempting step (judged best) from which nothing usable follows, and
    the planner's step; elsewhere behaves like the oracle."""

    def __init__(self, problem):
        super().__init__(problem)
        from hwm.logic import plan

        self.good = plan(problem).actions[0]
        self.trap = next(a for a in problem.ground_actions() if a.applicable(problem.init) and a != self.good)

    def generate(self, prompts, num_samples=1, **kw):
        from hwm.data.traces import search_completion
        from hwm.logic import parse_state

        out = []
        for prompt in prompts:
            state = parse_state(prompt.split("<state> ")[1].split("\n")[0])
            if state == self.problem.init:
                out.append([search_completion(self.problem, a, a.apply(state)).split(" | missing")[0]
                            for a in (self.trap, self.good)])
            elif state == self.trap.apply(self.problem.init):
                out.append(["garbage"] * num_samples)
            else:
                out.extend(super().generate([prompt], num_samples, **kw))
        return out

    def judge(self, prompts):
        from hwm.logic.codec import format_action
        from hwm.models.lwm.modeling_lwm import Judgement

        trap = format_action(self.trap)
        return [Judgement(0.95 if f"<action> {trap}\n" in p else 0.5, "ok", 1, "ok") for p in prompts]


def test_search_backtracks_out_of_a_dead_end():
    problem = load_task("loho/t5").problem()
    cfg = SearchConfig(beam_width=1, proposals=2, resample=0, goal_weight=0.0)
    found = plan_with_lwm(_DeadEndModel(problem), problem, cfg=cfg)
    assert found.reached_goal and check_plan(problem, found.actions).ok
    assert found.actions[0] != _DeadEndModel(problem).trap  # it left the trap for the set-aside step
    stuck = plan_with_lwm(_DeadEndModel(problem), problem, cfg=SearchConfig(**{**cfg.__dict__, "backtrack": False}))
    assert not stuck.reached_goal and "no usable proposal at step 2" in stuck.reason


class _LoopModel(_OracleModel):
    """Proposes the planner's first step, and from there only the step that undoes it."""

    def generate(self, prompts, num_samples=1, **_):
        from hwm.data.traces import search_completion
        from hwm.logic import parse_state, plan

        first = plan(self.problem).actions[0]
        after = first.apply(self.problem.init)
        undo = next(a for a in self.problem.ground_actions()
                    if a.applicable(after) and a.apply(after) == self.problem.init)
        out = []
        for prompt in prompts:
            state = parse_state(prompt.split("<state> ")[1].split("\n")[0])
            step = first if state == self.problem.init else undo
            out.append([search_completion(self.problem, step, step.apply(state)).split(" | missing")[0]] * num_samples)
        return out


def test_search_without_the_revisit_check_loops_but_does_not_crash():
    problem = load_task("loho/t5").problem()
    looping = plan_with_lwm(_LoopModel(problem), problem, cfg=SearchConfig(avoid_revisits=False, max_steps=5))
    assert not looping.reached_goal and len(looping.actions) == 5 and "within 5 steps" in looping.reason
    cut = plan_with_lwm(_LoopModel(problem), problem, cfg=SearchConfig(max_steps=5))
    assert len(cut.actions) == 1 and "no usable proposal at step 2" in cut.reason


def test_incomplete_state_believes_the_proposals_reasons_instead_of_rejecting_them():
    from hwm.data.traces import search_completion
    from hwm.models.lwm.search_lwm import Node, _collect

    problem = load_task("loho/t5").problem()
    step = next(a for a in problem.ground_actions() if a.applicable(problem.init) and a.pre)
    text = search_completion(problem, step, step.apply(problem.init)).split(" | missing")[0]
    hidden = sorted(step.pre)[0]
    partial = problem.init - {hidden}  # a precondition the estimator missed
    root = Node(partial, states=[partial])
    for incomplete, kept in ((False, 0), (True, 1)):
        children, effects = [], []
        _, rejected = _collect([[text]], [root], problem, SearchConfig(incomplete_state=incomplete), {partial},
                               children, effects)
        assert (rejected, len(children)) == (1 - kept, kept)
    # The believed precondition is restored, so the predicted next state is the true one; it is counted
    # (believe_weight charges it along the path).
    assert children[0][2] == step.apply(problem.init) and effects[0][2] == 1
    # A reason that contradicts a known atom still rejects.
    wrong = text.replace("because: ", f"because: (not {sorted(problem.init - {hidden})[0]}) ", 1)
    _, rejected = _collect([[wrong]], [root], problem, SearchConfig(incomplete_state=True), {partial}, [], [])
    assert rejected == 1


class _InventingModel(_OracleModel):
    """Besides the planner's step, proposes putting away an object it does not hold (believing it grasped):
    an invention that reaches a goal atom at once."""

    def generate(self, prompts, num_samples=1, **kw):
        from hwm.data.traces import search_completion
        from hwm.logic import parse_state

        out = super().generate(prompts, 1, **kw)
        for prompt, texts in zip(prompts, out, strict=True):
            state = parse_state(prompt.split("<state> ")[1].split("\n")[0])
            for act in self.problem.ground_actions():
                if act.name == "put-in" and act.add & (self.problem.goal - state) and not act.pre <= state:
                    text = search_completion(self.problem, act, act.apply(state | act.pre))
                    texts.append(text.split(" | missing")[0])
                    break
        return out


def test_an_incomplete_state_believes_hidden_facts_but_not_inventions():
    from hwm.logic.codec import format_atom
    from hwm.models.lwm.search_lwm import believed_state

    problem = load_task("loho/t5").problem()
    # The invented grasp is of an object the state places on the table: rejected even when believing is free.
    cfg = SearchConfig(incomplete_state=True, believe_weight=0.0, beam_width=1, max_steps=1, restarts=0,
                       backtrack=False)
    assert plan_with_lwm(_InventingModel(problem), problem, cfg=cfg).actions[0] == plan(problem).actions[0]
    where = next(a for a in sorted(problem.init) if a.predicate == "on")
    partial = problem.init - {where}  # the estimator missed everything it knew about this object
    assert believed_state(format_atom(where), problem, partial, frozenset()) == problem.init
    assert believed_state(f"(grasped {where.args[0]})", problem, problem.init, frozenset()) is None


class _UnluckyModel(_OracleModel):
    """Writes junk under the first search's sampling seeds and planner steps under any other."""

    def generate(self, prompts, num_samples=1, **kw):
        if kw["seed"] < 100_000:
            return [["garbage"] * num_samples for _ in prompts]
        return super().generate(prompts, num_samples, **kw)


def test_a_failed_search_restarts_with_other_seeds():
    problem = load_task("loho/t1").problem()
    once = plan_with_lwm(_UnluckyModel(problem), problem, cfg=SearchConfig(proposals=3, restarts=0))
    assert not once.reached_goal and once.restarts == 0
    again = plan_with_lwm(_UnluckyModel(problem), problem, cfg=SearchConfig(proposals=3, restarts=2))
    assert again.reached_goal and again.restarts == 1 and check_plan(problem, again.actions).ok
    assert again.proposals > once.proposals  # the failed search's proposals are counted too
    assert SearchConfig.greedy().restarts == 0  # greedy decoding is deterministic: nothing to restart


def test_fast_decoder_matches_generate(trained):
    """Our KV-cached loop gives generate()'s greedy continuations and judge scores, on a left-padded batch."""
    _, path = trained
    fast, slow = LogicalWorldModel.load(path), LogicalWorldModel.load(path)
    slow.inference.fast_decode = False
    assert fast._fast_decoder() is not None and slow._fast_decoder() is None
    from hwm.data.traces import search_prompt

    problems = [load_task(t).problem() for t in ("short/alphabet_soup_in_basket", "loho/t1")]
    prompts = [search_prompt(p, p.init) for p in problems] + ["<state> (handempty)"]  # different lengths
    a = fast.generate(prompts, max_new_tokens=30, stop_word="missing")
    b = slow.generate(prompts, max_new_tokens=30, stop_word="missing")
    assert a == b and all(len(g) == 1 for g in a)
    ja, jb = fast.judge(prompts), slow.judge(prompts)
    assert [j.text for j in ja] == [j.text for j in jb]
    assert max(abs(x.p_ok - y.p_ok) for x, y in zip(ja, jb, strict=True)) < 1e-4
    # sampling: one seed, one answer; the banned tokens never appear
    banned = fast.absent_object_tokens(sorted(problems[0].objects))
    s1 = fast.generate(prompts[:1], num_samples=4, temperature=1.0, max_new_tokens=30, seed=3, bad_words_ids=banned)
    s2 = fast.generate(prompts[:1], num_samples=4, temperature=1.0, max_new_tokens=30, seed=3, bad_words_ids=banned)
    assert s1 == s2 and len(s1[0]) == 4
    ids = {i for text in s1[0] for i in fast.tokenizer(text, add_special_tokens=False)["input_ids"]}
    assert not ids & {b[0] for b in banned if len(b) == 1}


def test_reading_a_prompt_once_for_all_its_samples_changes_no_sample(trained):
    _, path = trained
    model = LogicalWorldModel.load(path)
    from hwm.data.traces import search_prompt

    problems = [load_task(t).problem() for t in ("short/alphabet_soup_in_basket", "loho/t1")]
    ids = [model.prompt_ids(search_prompt(p, p.init)) for p in problems]  # different lengths
    dec, stop, pad = model._fast_decoder(), model._stop_ids("missing"), model.tokenizer.pad_token_id
    once = dec.decode(ids, 30, stop, pad, 1.0, generator=torch.Generator().manual_seed(5), repeats=3)
    rows = [i for i in ids for _ in range(3)]
    each = dec.decode(rows, 30, stop, pad, 1.0, generator=torch.Generator().manual_seed(5))
    assert once.tokens == each.tokens and len(once.tokens) == 6
    assert torch.allclose(once.first_logits, each.first_logits, atol=1e-5)


def test_rows_with_one_history_are_computed_once(trained, monkeypatch):
    """Samples of one prompt share a cache slot until they draw different tokens: greedy repeats of two prompts
    compute two rows per step, not eight, and sampled rows give the tokens of decoding each row on its own."""
    _, path = trained
    model = LogicalWorldModel.load(path)
    from hwm.data.traces import search_prompt
    from hwm.models.lwm.decode_lwm import FastDecoder

    problems = [load_task(t).problem() for t in ("short/alphabet_soup_in_basket", "loho/t1")]
    ids = [model.prompt_ids(search_prompt(p, p.init)) for p in problems]
    dec, stop, pad = model._fast_decoder(), model._stop_ids("missing"), model.tokenizer.pad_token_id
    computed: list[int] = []
    step = FastDecoder._step

    def counting(self, tokens, *args):
        computed.append(tokens.shape[0])
        return step(self, tokens, *args)

    monkeypatch.setattr(FastDecoder, "_step", counting)
    greedy = dec.decode(ids, 30, stop, pad, 0.0, repeats=4)
    assert len(computed) > 2 and set(computed[1:]) == {2}  # the prefill, then one row per prompt
    assert greedy.tokens[:4] == [greedy.tokens[0]] * 4 and greedy.tokens[4:] == [greedy.tokens[4]] * 4
    computed.clear()
    hot = dec.decode(ids, 30, stop, pad, 2.0, generator=torch.Generator().manual_seed(1), repeats=4)
    assert max(computed[1:]) > 2  # hot samples part ways ...
    alone = dec.decode([i for i in ids for _ in range(4)], 30, stop, pad, 2.0,
                       generator=torch.Generator().manual_seed(1))
    assert hot.tokens == alone.tokens  # ... and each keeps the history it drew


def test_a_prompt_head_read_once_changes_no_token(trained):
    """The objects and goal before <state> are read once for every prompt of a problem (and kept for the next
    call): the same tokens and first logits as reading every prompt whole."""
    _, path = trained
    model = LogicalWorldModel.load(path)
    from hwm.data.traces import search_prompt

    problem = load_task("loho/t1").problem()
    states = [problem.init, problem.init - {next(iter(sorted(problem.init)))}]  # two states, one head
    ids = [model.prompt_ids(search_prompt(problem, s)) for s in states]
    dec, stop, pad = model._fast_decoder(), model._stop_ids("missing"), model.tokenizer.pad_token_id
    boundary = model._head_boundary()
    assert boundary is not None and ids[0].count(boundary) == 1
    dec.heads.clear()
    for temperature in (0.0, 1.0):
        whole = dec.decode(ids, 30, stop, pad, temperature, generator=torch.Generator().manual_seed(2), repeats=3)
        head = dec.decode(ids, 30, stop, pad, temperature, generator=torch.Generator().manual_seed(2), repeats=3,
                          head_before=boundary)
        assert head.tokens == whole.tokens
        assert torch.allclose(head.first_logits, whole.first_logits, atol=1e-4)
    assert list(dec.heads) == [tuple(ids[0][:ids[0].index(boundary)])]  # read once, kept
    assert dec.decode(ids[:1], 5, stop, pad, head_before=boundary).tokens == dec.decode(ids[:1], 5, stop, pad).tokens


def test_judging_with_the_shared_state_read_once_gives_the_same_scores(trained):
    """Judge prompts split at <action>: the (objects, goal, state) head is read once per beam state."""
    _, path = trained
    fast, slow = LogicalWorldModel.load(path), LogicalWorldModel.load(path)
    slow.inference.fast_decode = False
    from hwm.data.traces import judge_prompt
    from hwm.logic.codec import format_action

    prompts = []
    for task in ("short/alphabet_soup_in_basket", "loho/t1"):
        problem = load_task(task).problem()
        for action in [a for a in problem.ground_actions() if a.applicable(problem.init)][:3]:
            prompts.append(judge_prompt(problem, problem.init, format_action(action), action.add, action.delete))
    heads, owners, suffixes = fast._shared_heads(prompts, [fast.prompt_ids(p) + fast._verdict_prefix()
                                                           for p in prompts])
    assert len(heads) == 2 and owners == [0, 0, 0, 1, 1, 1] and all(suffixes)  # two states, six actions
    ja, jb = fast.judge(prompts), slow.judge(prompts)
    assert [j.text for j in ja] == [j.text for j in jb]
    assert max(abs(x.p_ok - y.p_ok) for x, y in zip(ja, jb, strict=True)) < 1e-4


class _DetourModel(_OracleModel):
    """Under the first search's seeds it first stows the butter 2 (two needless steps), else plans optimally."""

    def generate(self, prompts, num_samples=1, **kw):
        from hwm.data.traces import search_completion
        from hwm.logic import parse_state
        from hwm.logic.codec import format_action

        if kw["seed"] >= 100_000:
            return super().generate(prompts, num_samples, **kw)
        by_text = {format_action(a): a for a in self.problem.ground_actions()}
        out = []
        for prompt in prompts:
            state = parse_state(prompt.split("<state> ")[1].split("\n")[0])
            detour = next((by_text[t] for t in ("(pick butter_2 table)", "(put-in butter_2 drawer_1)")
                           if by_text[t].applicable(state)), None)
            if detour is None:
                out.extend(super().generate([prompt], num_samples, **kw))
                continue
            out.append([search_completion(self.problem, detour, detour.apply(state)).split(" | missing")[0]
                        + " | missing"] * num_samples)
        return out


def test_best_of_returns_the_shortest_plan_the_searches_found():
    problem = load_task("loho/t1").problem()
    first = plan_with_lwm(_DetourModel(problem), problem, cfg=SearchConfig(proposals=2))
    assert first.reached_goal and len(first.actions) == 7 and check_plan(problem, first.actions).ok
    best = plan_with_lwm(_DetourModel(problem), problem, cfg=SearchConfig(proposals=2, best_of=2))
    assert best.reached_goal and len(best.actions) == 5 and check_plan(problem, best.actions).ok
    assert best.proposals > first.proposals and best.restarts == 0
    with pytest.raises(HwmError, match="best_of"):
        plan_with_lwm(_DetourModel(problem), problem, cfg=SearchConfig(best_of=0))


def test_a_resumed_run_goes_on_with_the_batches_it_had_not_seen():
    from hwm.training.lwm import _batches

    examples = [([1] * (1 + i % 7), [i]) for i in range(50)]
    collate = lambda b: [y[0] for _, y in b]  # which examples a batch holds
    whole = _batches(examples, 4, 0, collate)
    stream = [next(whole) for _ in range(30)]  # past one epoch (13 batches)
    resumed = _batches(examples, 4, 0, collate, skip=17)
    assert [next(resumed) for _ in range(13)] == stream[17:30]


def test_reason_constraint_allows_only_state_atoms_between_reasons(trained):
    from hwm.models.lwm.constrain_lwm import ReasonConstraint

    _, path = trained
    tok = LogicalWorldModel.load(path).tokenizer
    ids = lambda text: tok(text, add_special_tokens=False)["input_ids"]
    state = ["(handempty)", "(on butter_1 table)"]
    c = ReasonConstraint(tok, [state], owners=[0], vocab_size=len(tok))
    assert c.allowed() is None  # nothing is constrained before "because:"
    c.advance(ids(" because:")[:1])
    c.advance(ids(" because:")[1:])
    starts = {ids(" " + a)[0] for a in state} | {ids(" (not")[0], ids(" |")[0]}
    assert set(c.allowed()[0].nonzero().flatten().tolist()) == starts
    for t in ids(" (on butter_1"):  # inside an atom only its own continuation may follow
        c.advance([t])
    assert c.allowed()[0].nonzero().flatten().tolist() == [ids(" table)")[0]]
    negated = ids(" table) (not (closed drawer_1))")
    for k, t in enumerate(negated):  # a negated reason is free until its parentheses close
        assert (c.allowed() is None) == (k >= 3)  # table ##) | (not: free | ... ##) ##)
        c.advance([t])
    assert set(c.allowed()[0].nonzero().flatten().tolist()) == starts
    c.advance(ids(" |"))
    assert c.allowed() is None  # the field is over
    assert c.prefix_allowed(0, ids(" because: (on")) == [ids(" butter_1")[0]]


def test_grounded_decoding_writes_only_true_reasons(trained):
    from hwm.data.traces import search_prompt
    from hwm.logic.codec import format_atom
    from hwm.models.lwm.search_lwm import parse_because

    _, path = trained
    problem = load_task("loho/t2").problem()
    state = sorted(problem.init)
    fast, slow = LogicalWorldModel.load(path), LogicalWorldModel.load(path)
    slow.inference.fast_decode = False

    def reasons(model, grounded):
        outs = model.generate([search_prompt(problem, problem.init)], num_samples=24, temperature=0.6,
                              max_new_tokens=40, seed=0,
                              reason_atoms=[[format_atom(a) for a in state]] if grounded else None)[0]
        found = []
        for text in outs:
            field = text.split("because:")[1].split("|")[0] if "because:" in text else ""
            try:
                found.append(parse_because(field, problem)[0])
            except HwmError:
                found.append(None)
        return found

    for model in (fast, slow):
        grounded = reasons(model, True)
        assert sum(bool(r) for r in grounded) >= 4  # the field is written, and parses
        assert all(r <= problem.init for r in grounded if r is not None)
        # The micro model's free samples from the same seed write fewer true reasons (none when measured).
        free = reasons(model, False)
        assert sum(bool(r) and r <= problem.init for r in free) < sum(bool(r) for r in grounded)


class _WanderModel(_DeadEndModel):
    """At the start it proposes a tempting step off the plan (judged best) and the planner's step; from the
    tempting step on it keeps proposing moves that never undo it, so go nowhere; elsewhere it is the oracle.
    Judged like the dead-end model: the tempting step best."""

    def __init__(self, problem):
        super().__init__(problem)
        self.trap = next(a for a in sorted(problem.ground_actions(), key=str)
                         if a.applicable(problem.init) and a != self.good)
        self.lost = {self.trap.apply(problem.init)}

    def generate(self, prompts, num_samples=1, **kw):
        from hwm.data.traces import search_completion
        from hwm.logic import parse_state

        out = []
        for prompt in prompts:
            state = parse_state(prompt.split("<state> ")[1].split("\n")[0])
            if state == self.problem.init:
                steps = [self.trap, self.good]
            elif state in self.lost:
                step = next((a for a in sorted(self.problem.ground_actions(), key=str)
                             if a.applicable(state) and a.apply(state) not in self.lost | {self.problem.init}
                             and self.trap.add <= a.apply(state)), None)  # never undoes the tempting step
                if step is None:
                    out.append(["garbage"] * num_samples)
                    continue
                self.lost.add(step.apply(state))
                steps = [step]
            else:
                out.extend(super().generate([prompt], num_samples, **kw))
                continue
            out.append([search_completion(self.problem, a, a.apply(state)).split(" | missing")[0] for a in steps])
        return out


def test_best_first_search_leaves_a_branch_that_goes_nowhere():
    problem = load_task("loho/t5").problem()
    cfg = SearchConfig(beam_width=1, proposals=2, resample=0, restarts=0, max_steps=8)
    beam = plan_with_lwm(_WanderModel(problem), problem, cfg=cfg)
    assert beam.actions[0] == _WanderModel(problem).trap  # the beam holds on to the branch it took
    assert not beam.reached_goal
    tree = plan_with_lwm(_WanderModel(problem), problem, cfg=SearchConfig(**{**cfg.__dict__, "strategy": "best-first"}))
    assert tree.reached_goal and check_plan(problem, tree.actions).ok
    assert len(tree.actions) == len(plan(problem).actions)  # it went back and took the planner's path
    junk = plan_with_lwm(_OracleModel(problem, junk=True), problem,
                         cfg=SearchConfig(strategy="best-first", proposals=2, restarts=0))
    assert not junk.reached_goal and junk.reason == "search space exhausted"
    with pytest.raises(HwmError, match="strategy"):
        SearchConfig(strategy="astar")


def test_every_config_field_is_documented():
    for cls in CLASSES.values():
        assert undocumented(cls) == [], cls.__name__
    assert preset("micro").prompt_missing and not preset("paper").prompt_missing


def test_a_format_1_lwm_still_loads(trained, tmp_path):
    import shutil

    _, path = trained
    shutil.copytree(path, tmp_path / "old")
    new = json.loads((path / "config.json").read_text())
    flat = {**new["model"], **new["training"], **new["inference"], "vocab_size": new["derived"]["vocab_size"],
            "type": "lwm", "format_version": 1, "skip_dropped_states": False}
    del flat["prompt_missing"]  # flat configs from before the <missing> line lack the key
    (tmp_path / "old/config.json").write_text(json.dumps(flat))
    old, model = LogicalWorldModel.load(tmp_path / "old"), LogicalWorldModel.load(path)
    assert not old.cfg.prompt_missing and old.training_cfg == model.training_cfg
    old.cfg.prompt_missing = True
    ids = torch.tensor([model.prompt_ids("<state> (handempty) <propose>")])
    with torch.no_grad():
        assert torch.equal(old.lm(input_ids=ids).logits, model.lm(input_ids=ids).logits)
    (tmp_path / "old/config.json").write_text(json.dumps({**flat, "skip_dropped_states": True}))
    with pytest.raises(CheckpointError, match="skip_dropped_states=True, an option this hwm no longer has"):
        LogicalWorldModel.load(tmp_path / "old")
