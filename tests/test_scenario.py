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
    rooms = EdgeReward(shaping="geodesic", action_frame="path")   # the rooms worlds' default
    assert plain.reward == rooms and plain.world().edge_reward == rooms
    sc = parse_scenario(GOOD.replace("[train]", "[reward]\nviolation_penalty = 7\n"
                                                "shaping = \"progress\"\n[train]"))
    world = sc.world()
    assert world.edge_reward == EdgeReward(violation_penalty=7.0, shaping="progress",
                                           action_frame="path")
    S, G = sc.regions["S"], sc.regions["G"]
    task = EdgeTask(RegionSampler(S.region, 2), G, sc.regions["SAFE"], 20, world.edge_reward)
    env = task.env_factory(world)(4)
    (transform,) = [t for t in env.transform if isinstance(t, EdgeTaskTransform)]
    assert transform.violation_penalty == 7.0 and transform.progress and transform.path_frame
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


def test_the_default_scenario_is_the_shipped_or_refine_file():
    from autospec.scenario import scenario_dir

    sc = load_scenario("default")
    assert sc == load_scenario("demo") == load_scenario("or_refine")
    assert sc.name == "or_refine" and len(sc.graph.edges) == 4
    assert DEFAULT_SCENARIO == (scenario_dir() / "or_refine.toml").read_text()


@pytest.mark.parametrize("change,message", [
    (("kind = \"rooms\"", "kind = \"mars\""), r"\[env\].kind: must be one of"),
    (("G = { box = [[23, 23], [25, 25]] }", "G = { box = [[23, 23], [25]] }"),
     r"\[regions\].G.box\[1\]: expected 2 numbers"),
    (("G = { box", "G = { boks"), r"\[regions\].G: unknown key"),
    (("formula = \"achieve M;", "formula = \"achieve Q;"), "unknown region 'Q'"),
    (("threshold = 0.8", "treshold = 0.8"),
     r"\[search\]: unknown key 'treshold'; did you mean 'threshold'"),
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
    for bad in ("wall_box = [[0, 0], [1, 1]]", "wall_box = \"high\"",
                "wall = [[0, 0, 0], [1, 1, 1]]"):
        with pytest.raises(SpecError, match=r"arm.toml: \[env\].*wall"):
            parse_scenario(ARM.replace("wall_box = [[-0.3, 0.05, -0.1], [0.08, 0.07, 0.45]]", bad),
                           "arm.toml")


# ------------------------------------------------------------------ validation at load time
from pathlib import Path  # noqa: E402

from hypothesis import given, settings as hyp_settings, strategies as st  # noqa: E402

DATA = Path(__file__).parent / "data"
BAD = {  # file in tests/data/bad -> the table and key its message must name
    "action_noise_too_big": "[env].action_noise",
    "arm_key_in_rooms": "[env].wall_box",
    "ball_radius_string": "[regions].LAVA.ball[1]",
    "edge_budget_negative": "[search].edge_budget",
    "edge_budget_zero": "[search].edge_budget",
    "edge_horizon_fraction": "[env].edge_horizon",
    "edge_horizon_negative": "[env].edge_horizon",
    "edge_horizon_string": "[env].edge_horizon",
    "edge_horizon_zero": "[env].edge_horizon",
    "eval_episodes_zero": "[search].eval_episodes",
    "final_episodes_zero": "[search].final_episodes",
    "hull_margin_old_key": "[search]: unknown key 'hull_margin'; it is now "
                           "[search.refinement].margin",
    "max_refinements_negative": "[search].max_refinements",
    "name_escapes": ": name: '../../../escaped' cannot name a folder",
    "refine_no": "[search].refine: expected true or false, got 'no'",
    "refinement_margin_negative": "[search.refinement].margin",
    "region_wrong_dimension": "[regions].HIGH",
    "reward_shaping_unknown": "[reward].shaping",
    "rooms_wall_old_key": "[env]: unknown key 'wall'; it is now wall_thickness",
    "task_horizon_zero": "[env].task_horizon",
    "threshold_string": "[search].threshold: expected a number, got 'high'",
    "train_key_typo": "[train]: unknown key 'lrr'; did you mean 'lr'?",
    "learner_unknown": "[train].learner: unknown learner 'dqn'; choose one of ['ppo', 'sac']",
    "learner_sac_with_a_ppo_key": "[train]: unknown key 'minibatch_size'",
    "start_in_a_wall": "[env].start: the region 'START' has no free space",
    "arm_start_outside_workspace": "[env].start: the region 'S' reaches outside the workspace",
    "arm_start_in_the_wall": "[env].start: the region 'S' reaches into the wall",
}


def test_every_bad_file_has_an_expected_message():
    assert {p.stem for p in (DATA / "bad").glob("*.toml")} == set(BAD)


@pytest.mark.parametrize("name", sorted(BAD))
def test_a_bad_file_is_refused_at_load_naming_the_file_the_table_and_the_key(name):
    path = DATA / "bad" / f"{name}.toml"
    with pytest.raises(SpecError) as err:
        load_scenario(str(path))
    message = str(err.value)
    assert message.startswith(f"{path}: ") and BAD[name] in message, message


def test_the_tiny_file_that_the_bad_ones_change_loads():
    sc = load_scenario(str(DATA / "tiny.toml"))
    assert sc.name == "tiny" and sc.env.edge_horizon == 20 and sc.search.edge_budget == 4096


def test_a_folder_or_a_binary_file_is_not_a_scenario(tmp_path):
    with pytest.raises(SpecError, match="is a folder, not a scenario file"):
        load_scenario(str(tmp_path))
    binary = tmp_path / "weights.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(SpecError, match=f"{binary}: not a text file"):
        load_scenario(str(binary))


def test_a_file_saved_with_a_byte_order_mark_or_crlf_line_ends_loads(tmp_path):
    text = (DATA / "tiny.toml").read_text()
    bom, crlf = tmp_path / "bom.toml", tmp_path / "crlf.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + text.encode())
    crlf.write_bytes(text.replace("\n", "\r\n").encode())
    for path in (bom, crlf):
        assert load_scenario(str(path)).formula == "achieve R10"


def test_search_embeds_the_refinement_options_instead_of_copying_them():
    from autospec.refine.operators import OPERATOR_ORDER, RefineOptions
    from autospec.search import SearchConfig

    sc = load_scenario("avoid_refine")
    assert sc.search.refinement == RefineOptions(k=3, margin=0.05)    # [search.refinement] k = 3
    assert SearchConfig().refinement.margin == 0.05 and SearchConfig().operators == OPERATOR_ORDER
    assert not {"avoid_k", "hull_margin"} & set(SearchConfig.__dataclass_fields__)
    again = SearchConfig.from_dict(sc.search.to_dict())
    assert again == sc.search


def test_the_rooms_wall_thickness_and_the_arm_wall_box_have_their_own_names():
    sc = parse_scenario(GOOD.replace('layout = "nine_rooms"\n', "wall_thickness = 1.0\n"))
    assert sc.world().make_base_env(1).layout.wall == 1.0
    arm = parse_scenario(ARM)
    assert arm.env.wall_box == ((-0.3, 0.05, -0.1), (0.08, 0.07, 0.45))


def test_a_builtin_layout_refuses_custom_geometry():
    with pytest.raises(SpecError, match=r"x.toml: \[env\].layout: a built-in layout has its own "
                                        r"geometry; drop \['rows'\]"):
        parse_scenario(GOOD.replace('layout = "nine_rooms"', 'layout = "nine_rooms"\nrows = 4'),
                       "x.toml")


def test_the_world_builder_needs_no_scenario_module():
    import ast

    import autospec.env_config as module

    tree = ast.parse(Path(module.__file__).read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | \
        {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert "autospec.scenario" not in imported and "autospec.worlds" not in imported


def test_docs_scenario_md_is_the_generated_reference():
    from autospec.scenario_reference import reference_markdown

    docs = Path(__file__).parent.parent / "docs" / "scenario.md"
    assert docs.read_text() == reference_markdown(), \
        "docs/scenario.md is stale: autospec show --format > docs/scenario.md"


def test_every_key_of_every_table_is_documented_in_the_reference():
    import dataclasses

    from autospec.env_config import DoorConfig
    from autospec.refine.operators import RefineOptions
    from autospec.scenario import TABLES
    from autospec.scenario_reference import reference_markdown
    from autospec.settings import field_docs

    text = reference_markdown()
    for cls in (*TABLES.values(), DoorConfig, RefineOptions):
        docs = field_docs(cls)
        for name in (f.name for f in dataclasses.fields(cls)):
            assert docs.get(name), f"{cls.__name__}.{name} has no docstring"
            assert f"| `{name}` |" in text


POSITIVE_INTS = [("search", "edge_budget"), ("search", "eval_episodes"),
                 ("search", "final_episodes"), ("env", "edge_horizon"), ("env", "task_horizon"),
                 ("train", "num_epochs")]


@hyp_settings(max_examples=40, deadline=None)
@given(which=st.sampled_from(POSITIVE_INTS), value=st.one_of(
    st.integers(max_value=0), st.floats(allow_nan=True), st.text(max_size=3), st.booleans()))
def test_a_count_is_refused_unless_it_is_a_positive_integer(which, value):
    from autospec.scenario import TABLES

    table, key = which
    base = {"kind": "rooms", "start": "S"} if table == "env" else {}
    with pytest.raises(ValueError) as err:
        TABLES[table].from_dict({**base, key: value}, f"f.toml: [{table}]")
    assert f"f.toml: [{table}].{key}: " in str(err.value)


@hyp_settings(max_examples=40, deadline=None)
@given(value=st.integers(min_value=1, max_value=10**9))
def test_a_positive_integer_count_is_kept_exactly(value):
    from autospec.search import SearchConfig

    cfg = SearchConfig.from_dict({"edge_budget": value, "refine": False})
    assert cfg.edge_budget == value and SearchConfig.from_dict(cfg.to_dict()) == cfg


def test_unknown_keys_suggest_the_closest_known_one():
    with pytest.raises(SpecError, match=r"\[search\]: unknown key 'edge_budgte'; did you mean "
                                        r"'edge_budget'\?"):
        parse_scenario(GOOD.replace("threshold = 0.8", "edge_budgte = 10"), "t.toml")
    with pytest.raises(SpecError, match=r"unknown key\(s\) \['serach'\]; did you mean 'search'"):
        parse_scenario(GOOD + "\n[serach]\nx = 1\n", "t.toml")


def test_the_arm_world_draws_one_box_per_region_in_3d():
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    sc = parse_scenario(ARM, "arm.toml")
    fig = sc.world().draw(regions={n: r.region for n, r in sc.regions.items()})
    (ax,) = fig.axes
    assert ax.name == "3d"
    boxes = [c for c in ax.collections if isinstance(c, Line3DCollection)]
    assert len(boxes) == len(sc.regions) == 4                       # WALL, START, RED, GREEN
    assert sorted(t.get_text() for t in ax.texts) == sorted(sc.regions)


def test_a_start_region_over_two_rooms_starts_episodes_in_their_free_part_only():
    """`{ rooms = [[0, 0], [0, 1]] }` covers the wall between the rooms; the world's start
    sampler draws only from its free part, so resets (and exploring starts around them) never
    hit the wall. A start region inside one room is sampled exactly as before."""
    from autospec.envs.rooms import in_free_space, layout_tensors
    from autospec.envs.samplers import free_part

    text = GOOD.replace('S = { centre = [0, 0] }', 'S = { rooms = [[0, 0], [0, 1]] }')
    world = parse_scenario(text, "wide.toml").world()
    env = world.make_base_env(64)
    starts = world.initial(4096, torch.Generator().manual_seed(0))
    assert bool(in_free_space(starts, env.tables).all())
    assert bool((starts[:, 1] > 10).any()) and bool((starts[:, 1] < 8).any())  # both rooms
    env.reset()

    centre = parse_scenario(GOOD, "good.toml")
    region = centre.regions["S"].region
    boxes = world.free_boxes
    assert free_part(region, boxes) is region


def test_a_gridworld100_file_without_start_begins_in_the_mazes_own_start_region():
    sc = parse_scenario('[env]\nkind = "gridworld100"\nseed = 3\n[spec]\n'
                        'formula = "achieve M1 or achieve M2"\n', "maze.toml")
    assert sc.env.start_region == "Start"
    starts = sc.world().initial(16, torch.Generator().manual_seed(0))
    assert bool(sc.regions["Start"].region.contains(starts).all())
