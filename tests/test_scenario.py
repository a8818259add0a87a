"""Scenario loading, overrides and validation."""

import pytest

import swarm_mj
from swarm_mj.scenario import ScenarioError, from_dict, load_scenario, parse_value

PAPER = [
    "aggregation",
    "corridor",
    "formation-snake",
    "formation-square",
    "formation-triangle",
    "tracking-linear",
    "tracking-sawtooth",
    "tracking-sinusoidal",
]


def test_builtin_scenarios_are_the_papers_experiments():
    assert swarm_mj.builtin_scenarios() == PAPER


@pytest.mark.parametrize("name", PAPER)
def test_builtin_scenarios_load_and_round_trip(name):
    s = load_scenario(name)
    assert s.name == name and s.agents == 4
    again = from_dict({k: v for k, v in s.to_dict().items() if k != "source"}, source="x")
    assert again.replace(source=s.source) == s


def test_overrides_from_strings_and_mappings_agree():
    a = load_scenario("formation-square", ["swarm.agents=6", "planner.method=paper", "seed=3"])
    b = load_scenario("formation-square", {"swarm.agents": 6, "planner.method": "paper", "seed": 3})
    assert a == b and a.agents == 6 and a.planner.method == "paper" and a.seed == 3


def test_parse_value_reads_toml_or_falls_back_to_text():
    assert parse_value("6") == 6
    assert parse_value("2.5") == 2.5
    assert parse_value("true") is True
    assert parse_value("[1, 2, 3]") == [1, 2, 3]
    assert parse_value("square") == "square"


def test_user_file_by_path(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\niterations = 30\n[swarm]\nagents = 7\nformation = "v"\n')
    s = load_scenario(path)
    assert s.agents == 7 and s.swarm.formation == "v" and str(path) in s.source


BASE = 'name = "t"\niterations = 30\n[swarm]\nagents = 4\n'

BAD = [
    # (file body, words the one-line message must contain)
    ("iterations = 30\n[swarm]\nagents = 4\n", ["name", "missing"]),
    ('name = "t"\n[swarm]\nagents = 4\n', ["iterations", "missing"]),
    ('name = "t"\niterations = 30\n', ["swarm.agents", "missing"]),
    (BASE + "formaton = 'square'\n", ["swarm.formaton", "did you mean 'formation'"]),
    (BASE + "[planer]\n", ["planer", "did you mean 'planner'"]),
    (BASE.replace("agents = 4", "agents = 1"), ["swarm.agents", ">= 2"]),
    (BASE.replace("agents = 4", "agents = 'four'"), ["swarm.agents", "integer"]),
    (BASE.replace("agents = 4", "agents = 4.5"), ["swarm.agents", "integer"]),
    (BASE + "spacing = -2.0\n", ["swarm.spacing", "> 0"]),
    (BASE + "comm_range = 0\n", ["swarm.comm_range", "> 0"]),
    (BASE + "comm_range = nan\n", ["swarm.comm_range", "finite"]),
    (BASE + "safety_distance = inf\n", ["swarm.safety_distance", "finite"]),
    (BASE + "formation = 'hexagon'\n", ["swarm.formation", "not one of"]),
    (BASE + "formation = 'sqaure'\n", ["did you mean 'square'"]),
    (BASE + "formation = 'offsets'\n", ["swarm.offsets", "required"]),
    (BASE + "formation = 'offsets'\noffsets = [[0,0,0],[2,0,0]]\n", ["swarm.offsets", "4 rows"]),
    (
        BASE + "formation = 'offsets'\noffsets = [[0,0],[2,0],[0,2],[2,2]]\n",
        ["offsets", "3 numbers"],
    ),
    (BASE + "start = [[0,0,1],[3,0,1]]\n", ["swarm.start", "4 positions"]),
    (BASE + "start = 'everywhere'\n", ["swarm.start", "random"]),
    (BASE + "start_box = [[0,0,0],[0,5,5]]\n", ["swarm.start_box", "must exceed"]),
    (BASE + "spacing = 0.2\nsafety_distance = 0.5\n", ["swarm.spacing", "safety_distance"]),
    (BASE + "[leader]\nid = 4\n", ["leader.id", "< swarm.agents"]),
    (BASE + "[leader]\nswitch_every = -1\n", ["leader.switch_every", ">= 0"]),
    (BASE + "[mission]\nkind = 'tracking'\nend = [1,0,1]\n", ["mission.trajectory", "required"]),
    (BASE + "[mission]\nkind = 'tracking'\ntrajectory = 'linear'\n", ["mission.end", "required"]),
    (BASE + "[mission]\nkind = 'goal'\n", ["mission.goal", "required"]),
    (BASE + "[mission]\nkind = 'patrol'\n", ["mission.kind", "not one of"]),
    (BASE + "[mission]\ntrajectory = 'linear'\n", ["mission.trajectory", "only used"]),
    (BASE + "[planner]\ndt = 0\n", ["planner.dt", "> 0"]),
    (BASE + "[planner]\nmax_speed = 1e9\n", ["planner.max_speed", "<="]),
    (BASE + "[planner]\nmethod = 'newton'\n", ["planner.method", "not one of"]),
    (BASE + "[planner]\nstep = 1.5\n", ["planner.step", "(0, 1]"]),
    (BASE + "[planner]\nadaptive = 'yes'\n", ["planner.adaptive", "true or false"]),
    (BASE + "[[obstacles]]\nkind = 'sphere'\ncenter = [0,0,0]\n", ["obstacles[0].kind"]),
    (BASE + "[[obstacles]]\nkind = 'box'\ncenter = [0,0,0]\n", ["obstacles[0].size", "missing"]),
    (
        BASE + "[[obstacles]]\nkind = 'box'\ncenter = [0,0,0]\nsize = [1,0,1]\n",
        ["obstacles[0].size", "> 0"],
    ),
    (
        BASE + "[[obstacles]]\nkind = 'cylinder'\ncenter = [0,0,0]\nradius = 1\n",
        ["obstacles[0].height"],
    ),
    (
        BASE + "[[obstacles]]\nkind = 'cylinder'\ncenter = [0,0]\nradius = 1\nheight = 1\n",
        ["obstacles[0].center"],
    ),
    (
        BASE + "[faults]\nleader_loss_iteration = 30\n",
        ["faults.leader_loss_iteration", "< iterations"],
    ),
    ("name = 't'\niterations = 30\n[swarm\nagents = 4\n", ["not valid TOML"]),
    (BASE.replace("agents = 4", "agents = 5000"), ["swarm.agents", "<= 2048"]),
    (BASE + "columns = 3\n", ["swarm.columns", "only used with"]),
    (
        BASE + "[mission]\nkind = 'goal'\ngoal = [1,0,1]\nend = [3,0,1]\n",
        ["mission.end", "only used"],
    ),
    (
        BASE
        + "[mission]\nkind = 'tracking'\ntrajectory = 'linear'\nend = [3,0,1]\namplitude = 1\n",
        ["mission.amplitude", '"sawtooth" or "sinusoidal"'],
    ),
    (BASE + "[mission]\nkind = 'goal'\ngoal = [1,0,0]\n", ["mission.goal", "above the floor"]),
    (BASE + "[planner]\nfeedforward = 1.0\n", ["planner.feedforward", "< 1"]),
]


@pytest.mark.parametrize(("body", "words"), BAD, ids=[w[0] for _, w in BAD])
def test_bad_scenarios_give_one_line_naming_the_field(tmp_path, body, words):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    for word in words:
        assert word in message


def test_not_utf8(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "caf\xe9"\niterations = 3\n[swarm]\nagents = 4\n')
    with pytest.raises(ScenarioError, match="not UTF-8"):
        load_scenario(path)


def test_unknown_scenario_suggests_a_builtin():
    with pytest.raises(ScenarioError, match="did you mean 'corridor'"):
        load_scenario("coridor")


@pytest.mark.parametrize(
    ("override", "words"),
    [
        ("swarm.agnets=5", ["swarm.agnets", "did you mean 'agents'"]),
        ("swarn.agents=5", ["swarn", "did you mean 'swarm'"]),
        ("swarm.agents=0", ["swarm.agents", ">= 2"]),
        ("a.b.c=1", ["a", "unknown table"]),
        ("faults.wnd.gust_std=1", ["faults.wnd", "did you mean 'wind'"]),
        ("swarm.agents.x=1", ["swarm.agents", "not a table"]),
        ("a.b.c.d=1", ["expected KEY, TABLE.KEY or TABLE.KEY.SUBKEY"]),
    ],
)
def test_bad_overrides(override, words):
    with pytest.raises(ScenarioError) as info:
        load_scenario("formation-square", [override])
    for word in words:
        assert word in str(info.value)


def test_override_without_equals_sign():
    with pytest.raises(ScenarioError, match="KEY=VALUE"):
        load_scenario("formation-square", ["swarm.agents"])


def test_start_positions_too_close_or_inside_an_obstacle(tmp_path):
    close = BASE + "start = [[0,0,1],[0.1,0,1],[3,0,1],[0,3,1]]\n"
    inside = (
        BASE
        + "start = [[0,0,1],[2,0,1],[4,0,1],[6,0,1]]\n"
        + "[[obstacles]]\nkind = 'box'\ncenter = [4,0,1]\nsize = [1,1,1]\n"
    )
    for body, words in [
        (close, ["swarm.start", "agents 0 and 1"]),
        (inside, ["swarm.start", "agent 2", "obstacles[0]"]),
    ]:
        path = tmp_path / "s.toml"
        path.write_text(body)
        with pytest.raises(ScenarioError) as info:
            swarm_mj.simulate(path)
        assert all(w in str(info.value) for w in words)


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (
            "start = [[0,0,-1],[2,0,1],[4,0,1],[6,0,1]]\n",
            ["swarm.start", "agent 0", "below the floor"],
        ),
        ("start = [[0,0,1],[2,0,1],[4,0,1],[60,0,1]]\n", ["swarm.start", "connected graph"]),
        ("start_box = [[0,0,0],[5,5,5]]\n", ["swarm.start_box", "vehicle radius"]),
        ("safety_distance = 0.1\nspacing = 0.5\n", ["swarm.safety_distance", "diameter"]),
    ],
)
def test_physically_impossible_starts_and_distances(tmp_path, extra, words):
    path = tmp_path / "s.toml"
    path.write_text(BASE + extra)
    with pytest.raises(ScenarioError) as info:
        swarm_mj.simulate(path)
    assert "\n" not in str(info.value)
    assert all(w in str(info.value) for w in words), str(info.value)


def test_vehicle_that_does_not_compile(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><geom type='nonsense'/></body></worldbody></mujoco>")
    path = tmp_path / "s.toml"
    path.write_text(BASE + f"vehicle = '{bad}'\n")
    with pytest.raises(ScenarioError) as info:
        swarm_mj.simulate(path)
    assert "swarm.vehicle" in str(info.value) and "\n" not in str(info.value)


def test_same_file_by_relative_or_absolute_path_resolves_the_same(tmp_path, monkeypatch):
    path = tmp_path / "s.toml"
    path.write_text(BASE)
    monkeypatch.chdir(tmp_path)
    assert load_scenario("s.toml") == load_scenario(path)


def test_vehicle_that_does_not_exist(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(BASE + "vehicle = 'no/such/drone.xml'\n")
    with pytest.raises(ScenarioError, match="swarm.vehicle"):
        swarm_mj.simulate(path)


def test_random_start_that_cannot_be_placed(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(BASE.replace("agents = 4", "agents = 50") + "start_box = [[0,0,1],[1,1,2]]\n")
    with pytest.raises(ScenarioError, match="swarm.start_box: could not place 50 agents"):
        swarm_mj.simulate(path)


def test_physics_timestep_key():
    s = load_scenario("formation-square", {"physics.timestep": 0.001})
    assert s.physics.timestep == 0.001
    with pytest.raises(ScenarioError, match="physics.timestep"):
        load_scenario("formation-square", {"physics.timestep": -1.0})


def test_safety_distance_scales_to_the_vehicle_where_the_scenario_sets_none():
    from swarm_mj.common.paths import vehicle_path
    from swarm_mj.scenario.vehicle_size import SAFETY_MARGIN, collision_radius

    small = load_scenario("formation-square")
    assert small.swarm.safety_distance == 0.5  # the Crazyflie is 0.13 m across
    wide = load_scenario("formation-square", {"swarm.vehicle": "research_quad"})
    radius = collision_radius(str(vehicle_path("research_quad").resolve()))
    assert radius > 0.1  # wider than the 0.5 m default leaves room for
    expected = 2 * radius + SAFETY_MARGIN
    assert expected <= wide.swarm.safety_distance < expected + 1e-3  # rounded up to the mm
    # A value the scenario sets is kept, and the resolved scenario repeats the derived one.
    kept = {"swarm.vehicle": "research_quad", "swarm.safety_distance": 0.6}
    assert load_scenario("formation-square", kept).swarm.safety_distance == 0.6
    resolved = {k: v for k, v in wide.to_dict().items() if k != "source"}
    assert from_dict(resolved).swarm.safety_distance == wide.swarm.safety_distance
