import pytest
import torch

from autospec.scenario import DEFAULT_SCENARIO, load_scenario, parse_scenario
from autospec.specs import SpecError
from autospec.specs.graph import compile_graph

GOOD = """
name = "t"
[env]
kind = "rooms"
layout = "nine_rooms"
start = "S"
blocked = [[[2, 1], [2, 2]]]
doors = [{ rooms = [[1, 2], [2, 2]], width = 1.0, offset = 1.5 }]
[regions]
S = { centre = [0, 0] }
G = { box = [[23, 23], [25, 25]] }
L = { ball = [[13, 4], 1.5] }
M = { rooms = [[2, 0], [2, 1]] }
SAFE = { expr = "!L" }
[spec]
formula = "achieve M; achieve G ensuring SAFE"
[search]
threshold = 0.8
[train]
preset = "fast"
num_envs = 64
frames_per_batch = 2048
minibatch_size = 512
"""


def test_good_scenario_parses():
    sc = parse_scenario(GOOD, "good.toml")
    assert sc.name == "t" and sc.search.threshold == 0.8 and sc.train.num_envs == 64
    assert set(sc.regions) == {"S", "G", "L", "M", "SAFE"}
    g = compile_graph(sc.spec)
    assert len(g.edges) == 2
    lo, hi = sc.regions["M"].bounding_box()
    assert list(lo) == [20, 0] and list(hi) == [28, 18]


def test_reward_table_reaches_every_edge_task():
    from autospec.edges import EdgeTask
    from autospec.envs.edge_task import EdgeReward, EdgeTaskTransform
    from autospec.envs.samplers import RegionSampler
    from autospec.trainers import PPOLearner

    plain = parse_scenario(GOOD, "good.toml")
    assert plain.reward == EdgeReward() and plain.world().edge_reward == EdgeReward()
    sc = parse_scenario(GOOD.replace("[train]", "[reward]\nviolation_penalty = 7\n"
                                                "shaping = \"progress\"\n[train]"))
    world = sc.world()
    assert world.edge_reward == EdgeReward(violation_penalty=7.0, shaping="progress")
    S, G = sc.regions["S"], sc.regions["G"]
    task = EdgeTask(RegionSampler(S.region, 2), G, sc.regions["SAFE"], 20, world.edge_reward)
    env = task.env_factory(world)(4)
    (transform,) = [t for t in env.transform if isinstance(t, EdgeTaskTransform)]
    assert transform.violation_penalty == 7.0 and transform.progress
    geo = parse_scenario(GOOD.replace("[train]", "[reward]\nshaping = \"geodesic\"\n"
                                                 "geodesic_cell = 0.5\n[train]")).world()
    geo_env = EdgeTask(task.start, G, sc.regions["SAFE"], 20, geo.edge_reward).env_factory(geo)(2)
    (geo_transform,) = [t for t in geo_env.transform if isinstance(t, EdgeTaskTransform)]
    assert geo_transform.geodesic is not None and geo_transform.geodesic.cell == 0.5
    # the layout's own walls: the blocked door (2,1)-(2,2) makes R21's way to G go round
    r21 = torch.tensor([[24.0, 14.0]])
    assert float(geo_transform.geodesic(r21)[0]) > 14.0
    default = EdgeTask(task.start, G, sc.regions["SAFE"], 20)
    learner = PPOLearner()
    assert task.key(learner, 0) != default.key(learner, 0)   # a different task, a new cache entry


def test_action_noise_reaches_the_rooms_env_and_is_checked():
    sc = parse_scenario(GOOD.replace('start = "S"', 'start = "S"\naction_noise = 0.1'))
    assert sc.world().make_base_env(2).action_noise == 0.1
    with pytest.raises(SpecError, match=r"n.toml.*\[env\].action_noise"):
        parse_scenario(GOOD.replace('start = "S"', 'start = "S"\naction_noise = 2'), "n.toml")


def test_default_scenario_parses():
    sc = load_scenario("default")
    assert sc.name == "demo" and len(sc.graph.edges) == 4
    assert parse_scenario(DEFAULT_SCENARIO).formula == sc.formula


@pytest.mark.parametrize("change,message", [
    (("kind = \"rooms\"", "kind = \"mars\""), r"\[env\].kind: must be one of"),
    (("G = { box = [[23, 23], [25, 25]] }", "G = { box = [[23, 23], [25]] }"),
     r"\[regions\].G.box\[1\]: expected 2 numbers"),
    (("G = { box", "G = { boks"), r"\[regions\].G: unknown key"),
    (("formula = \"achieve M;", "formula = \"achieve Q;"), "unknown region 'Q'"),
    (("threshold = 0.8", "treshold = 0.8"), r"\[search\]: unknown key 'treshold'; did you mean 'threshold'"),
    (("num_envs = 64", "num_envs = \"many\""), r"\[train\]"),
    (("start = \"S\"", "start = \"NOPE\""), r"\[env\].start: unknown region 'NOPE'"),
    (("[spec]", "[spec"), "invalid TOML"),
    (("layout = \"nine_rooms\"", "layout = \"ten_rooms\""), r"\[env\].layout: must be one of"),
    (("SAFE = { expr = \"!L\" }", "SAFE = { expr = \"!L &\" }"), r"\[regions\].SAFE.expr"),
    (("[train]", "[reward]\npenalty = 3\n[train]"), r"\[reward\]: unknown key 'penalty'"),
    (("[train]", "[reward]\nsuccess_bonus = \"big\"\n[train]"),
     r"\[reward\].success_bonus: expected a number"),
    (("[train]", "[reward]\nscale = 0\n[train]"), r"\[reward\].scale: must be > 0"),
    (("[train]", "[reward]\nshaping = \"geodesic\"\ngeodesic_cell = 0\n[train]"),
     r"\[reward\].geodesic_cell: must be > 0"),
    (("[train]", "[reward]\nshaping = \"sparse\"\n[train]"),
     r"\[reward\].shaping: must be one of distance, progress, geodesic"),
])
def test_bad_scenarios_name_file_key_and_problem(change, message):
    old, new = change
    assert old in GOOD
    with pytest.raises(SpecError, match=message) as err:
        parse_scenario(GOOD.replace(old, new), "bad.toml")
    assert "bad.toml" in str(err.value)


def test_unknown_scenario_name_lists_shipped_ones():
    with pytest.raises(SpecError, match="no scenario file 'nope'"):
        load_scenario("nope")


@pytest.mark.parametrize("name", ["reach_refine", "avoid_refine", "add_refine", "past_refine", "or_refine",
                                  "gridworld100", "panda_wall"])
def test_shipped_scenarios_parse_and_compile(name):
    sc = load_scenario(name, seed=1)
    g = sc.graph
    assert g.finals and g.edges
    g.check_state_dim(sc.env.state_dim)
    assert sc.env.start_region in sc.regions


ARM = """
[env]
kind = "point3d"
start = "START"
wall_box = [[-0.3, 0.05, -0.1], [0.08, 0.07, 0.45]]
[regions]
START = { box = [[-0.12, -0.10, 0.14], [0.12, -0.06, 0.18]] }
[spec]
formula = "(achieve RED ensuring !WALL); (achieve GREEN ensuring !WALL)"
"""


def test_arm_scenarios_set_the_wall_and_override_the_builtin_regions():
    from autospec.envs.panda import panda_wall_task

    sc = parse_scenario(ARM, "arm.toml")
    builtin = panda_wall_task()
    assert sc.regions["WALL"].region.hi[0] == 0.08                 # [env].wall
    assert sc.regions["START"].region.lo[0] == -0.12               # [regions] wins
    assert sc.regions["RED"].region == builtin.regions["RED"]      # the rest: built in
    env = sc.world().make_base_env(2)
    assert env.params.wall.hi[0] == 0.08                           # the physics uses it too
    assert parse_scenario(ARM.replace("wall_box = [[-0.3, 0.05, -0.1], [0.08, 0.07, 0.45]]\n", "")
                          ).regions["WALL"].region == builtin.regions["WALL"]
    for bad in ("wall_box = [[0, 0], [1, 1]]", "wall_box = \"high\"", "wall = [[0, 0, 0], [1, 1, 1]]"):
        with pytest.raises(SpecError, match=r"arm.toml: \[env\].*wall"):
            parse_scenario(ARM.replace("wall_box = [[-0.3, 0.05, -0.1], [0.08, 0.07, 0.45]]", bad),
                           "arm.toml")
