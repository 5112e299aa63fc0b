"""The edge learner a scenario chooses (`[train] learner`, `--learner`) and the defaults each
world gives its scenarios (`autospec.env_config.world_defaults`)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from hypothesis import given, strategies as st

from autospec.cli import main
from autospec.env_config import (DISCOUNT_HORIZONS, REWARD_SCALE_HORIZON, horizon_discount,
                                 horizon_reward_scale)
from autospec.io import read_json
from autospec.scenario import load_scenario, parse_scenario, scenario_dir
from autospec.specs import SpecError
from autospec.sweep import resolve_scenario
from autospec.trainers import PPOConfig, PPOLearner, SACConfig, SACLearner

DATA = Path(__file__).parent / "data"
TINY = (DATA / "tiny.toml").read_text()
TINY_NO_TRAIN = TINY[:TINY.index("[train]")]
"""the tiny one-edge rooms file without its [train] table: the world's learner and defaults"""

ARM = """
[env]
kind = "{kind}"
edge_horizon = {horizon}
[spec]
formula = "achieve RED ensuring !WALL"
"""


def test_the_file_names_the_learner_and_its_table_is_checked_against_that_learner():
    sac = parse_scenario(TINY_NO_TRAIN + '[train]\nlearner = "sac"\nbatch_size = 64\n')
    assert isinstance(sac.train, SACConfig) and sac.train.batch_size == 64
    assert sac.learner_name == "sac" and isinstance(sac.make_learner(), SACLearner)
    ppo = parse_scenario(TINY)
    assert isinstance(ppo.train, PPOConfig) and isinstance(ppo.make_learner(), PPOLearner)
    with pytest.raises(SpecError, match=r"f.toml: \[train\]: unknown key 'batch_size'"):
        parse_scenario(TINY_NO_TRAIN + '[train]\nlearner = "ppo"\nbatch_size = 64\n', "f.toml")
    with pytest.raises(SpecError, match=r"f.toml: \[train\].learner: unknown learner 'sacc'; "
                                        r"choose one of \['ppo', 'sac'\]; did you mean 'sac'"):
        parse_scenario(TINY_NO_TRAIN + '[train]\nlearner = "sacc"\n', "f.toml")


def test_the_command_line_learner_overrides_the_file_and_reaches_sweep_trials():
    text = TINY_NO_TRAIN + '[train]\nlearner = "sac"\nnum_envs = 32\n'
    assert isinstance(parse_scenario(text, learner="ppo").train, PPOConfig)
    assert parse_scenario(text, learner="ppo").train.num_envs == 32   # shared keys carry over
    assert isinstance(load_scenario("or_refine", learner="sac").train, SACConfig)
    ref = resolve_scenario("or_refine", "sac")
    assert isinstance(ref.load(seed=1).train, SACConfig)
    with pytest.raises(SpecError, match=r"tiny.toml: \[train\].preset: unknown preset 'fast'"):
        load_scenario(str(DATA / "tiny.toml"), learner="sac")   # a PPO table, read as SAC's


def test_a_learner_the_command_line_does_not_know_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "or_refine", "--learner", "dqn", "--out", str(tmp_path / "r")])
    assert e.value.code == 2 and "--learner: invalid choice: 'dqn'" in capsys.readouterr().err
    bad = DATA / "bad" / "learner_unknown.toml"
    assert main(["run", str(bad), "--out", str(tmp_path / "r"), "--logger", "none"]) == 2
    assert f"{bad}: [train].learner: unknown learner 'dqn'" in capsys.readouterr().err
    assert main(["run", "or_refine", "--learner", "sac", "--baseline", "monolithic", "--out",
                 str(tmp_path / "r")]) == 2
    assert "the monolithic baseline trains with PPO" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_the_learner_flag_of_run_and_sweep_reaches_the_scenario():
    from autospec.cli import _load, build_parser

    args = build_parser().parse_args(["run", "or_refine", "--learner", "sac"])
    assert isinstance(_load(args, "run").train, SACConfig)
    assert isinstance(_load(build_parser().parse_args(["run", "or_refine"]), "run").train,
                      PPOConfig)
    assert build_parser().parse_args(["sweep", "or_refine", "--learner", "sac"]).learner == "sac"


@pytest.mark.slow
def test_a_scenario_whose_learner_is_sac_learns_a_rooms_edge_end_to_end(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_NO_TRAIN.replace("edge_budget = 4096", "edge_budget = 6144")
                    + '[train]\nlearner = "sac"\nnum_envs = 32\nframes_per_batch = 256\n'
                      "init_random_frames = 512\nutd_ratio = 0.25\n")
    out = tmp_path / "run"
    assert main(["run", str(path), "--out", str(out), "--logger", "none"]) == 0
    result = read_json(out / "result.json")
    assert result["train"]["learner"] == "sac" and read_json(out / "run.json")[
        "train"]["learner"] == "sac"
    (edge,) = result["edges"]
    assert edge["env_steps"] >= 6144 and result["success_probability"] >= 0.9, result


def test_each_world_gives_its_defaults_and_the_file_overrides_them():
    rooms = parse_scenario(TINY_NO_TRAIN)
    assert rooms.reward.shaping == "geodesic" and rooms.train.early_stop_success == 0.98
    assert rooms.train.reward_scale == 1.0 and not rooms.search.warm_start
    assert parse_scenario(TINY_NO_TRAIN + '[reward]\nshaping = "distance"\n'
                          ).reward.shaping == "distance"
    assert rooms.train.gamma == horizon_discount(20) < PPOConfig().gamma
    long = parse_scenario(TINY_NO_TRAIN.replace("edge_horizon = 20", "edge_horizon = 60"))
    assert long.train.reward_scale == 0.25 and long.train.gamma == horizon_discount(60)
    assert parse_scenario(TINY_NO_TRAIN + "[train]\ngamma = 0.9\n").train.gamma == 0.9
    maze = load_scenario("gridworld100", seed=1)
    assert maze.search.warm_start and maze.train.normalize_observations
    assert maze.reward.action_frame == rooms.reward.action_frame == "path"
    assert (maze.train.restart_after, maze.train.give_up_after) == (0, 0)
    assert maze.train.reward_scale == horizon_reward_scale(150) == 0.04
    panda = parse_scenario(ARM.format(kind="panda", horizon=3))
    assert (panda.train.num_envs, panda.train.minibatch_size, panda.search.eval_episodes) == \
        (8, 256, 64)
    point = parse_scenario(ARM.format(kind="point3d", horizon=3))
    assert point.train.num_envs == PPOConfig().num_envs and point.search.eval_episodes == 500
    assert panda.train.gamma == point.train.gamma == PPOConfig().gamma   # not rooms-like
    panda_sac = parse_scenario(ARM.format(kind="panda", horizon=3), learner="sac")
    assert panda_sac.train.num_envs == 8    # the world's keys that SAC's table has
    assert parse_scenario(ARM.format(kind="panda", horizon=3) + "[train]\nnum_envs = 4\n"
                          "frames_per_batch = 1024\n").train.num_envs == 4


@given(st.integers(1, 10_000), st.integers(1, 10_000))
def test_the_discount_grows_with_the_edge_horizon_within_its_bounds(a, b):
    lo, hi = sorted((a, b))
    assert 0.95 <= horizon_discount(lo) <= horizon_discount(hi) <= 0.99
    effective = 1 / (1 - horizon_discount(lo))
    assert horizon_discount(lo) in (0.95, 0.99) or \
        abs(effective - DISCOUNT_HORIZONS * lo) < 0.01 * effective


@given(st.integers(1, 10_000), st.integers(1, 10_000))
def test_the_reward_scale_shrinks_with_the_edge_horizon_and_is_one_for_short_edges(a, b):
    lo, hi = sorted((a, b))
    assert 0 < horizon_reward_scale(hi) <= horizon_reward_scale(lo) <= 1.0
    assert (horizon_reward_scale(lo) == 1.0) == (lo <= REWARD_SCALE_HORIZON)


def test_ppo_config_is_the_default_preset():
    assert PPOConfig() == PPOConfig.preset("fast") == PPOConfig.from_dict({})
    assert PPOConfig.preset("paper") != PPOConfig()


def test_the_shipped_files_pin_no_learner_settings_and_explain_every_reward_pin():
    for path in sorted(scenario_dir().glob("*.toml")):
        raw = tomllib.loads(path.read_text())
        assert "train" not in raw, f"{path.name} pins [train] {sorted(raw['train'])}"
        lines = path.read_text().splitlines()
        if "reward" in raw:
            header = next(line for line in lines if line.startswith("[reward]"))
            assert "#" in header, f"{path.name}: [reward] without a comment saying why"
        assert not {"eval_episodes", "final_episodes", "warm_start"} & set(raw.get("search", {}))


@pytest.mark.parametrize("learner", ["ppo", "sac"])
def test_the_arm_worlds_batches_fit_the_simulators_one_process_may_hold(learner):
    """Every batch the defaults build on the arm (training copies, evaluations, the final
    evaluation and PPO's early-stop check) stays within MAX_PANDA_ENVS simulators: episodes
    beyond the world's copies run in rounds."""
    from autospec.envs.panda import MAX_PANDA_ENVS
    from autospec.trainers.protocol import copies_per_call

    sc = load_scenario("panda_wall", learner=learner)
    world = sc.world()
    episodes = [sc.search.eval_episodes, sc.search.final_episodes]
    if learner == "ppo":
        episodes.append(sc.train.early_stop_check)
    batches = [sc.train.num_envs] + [copies_per_call(world, n) for n in episodes]
    assert max(batches) <= MAX_PANDA_ENVS, batches
    assert sc.search.final_episodes >= 256     # end-to-end intervals narrower than 0.1
