import functools
import json
import pickle
import sys

import gymnasium
import numpy as np
import pytest
from env_server import catalog, errors
from env_server.catalog import Catalog, EnvEntry, KwargSpec, ObservationConfig, episode_limit
from gymnasium.vector import SyncVectorEnv

PAPER_IDS = [
    "CartPole-v1",
    "LunarLander-v3",
    "BipedalWalker-v3",
    "Pendulum-v1",
    "Reacher-v5",
    "RobotGridWorld-v0",
    "Robot2DReach-v0",
    "RobotGrasp-v0",
    "RobotGraspDiscrete-v0",
]


@pytest.fixture(scope="module")
def cat():
    return Catalog()


def test_default_ids(cat):
    from dm_control import manipulation, suite  # after env_server, which picks the EGL backend

    ids = cat.ids()
    assert ids == sorted(ids)
    dm = [i for i in ids if i.startswith("dm_control/")]
    assert len(dm) == len(suite.ALL_TASKS) + len(manipulation.ALL)
    assert set(ids) == set(PAPER_IDS) | set(dm)
    assert {
        "dm_control/reacher/easy",
        "dm_control/manipulation/lift_brick_vision",
        "dm_control/manipulation/reach_site_vision",
    } <= set(dm)


def test_entries_flags(cat):
    flags = {
        i: (cat.get(i).source, cat.get(i).heavy, cat.get(i).supports_pixels, cat.get(i).has_q_star)
        for i in PAPER_IDS + ["dm_control/reacher/easy", "dm_control/manipulation/lift_brick_vision"]
    }
    assert flags == {
        "CartPole-v1": ("gymnasium", False, True, False),
        "LunarLander-v3": ("gymnasium", True, True, False),
        "BipedalWalker-v3": ("gymnasium", True, True, False),
        "Pendulum-v1": ("gymnasium", False, True, False),
        "Reacher-v5": ("gymnasium", True, True, False),
        "RobotGridWorld-v0": ("project", False, True, True),
        "Robot2DReach-v0": ("project", False, True, False),
        "RobotGrasp-v0": ("project", True, True, False),
        "RobotGraspDiscrete-v0": ("project", True, True, False),
        "dm_control/reacher/easy": ("dm_control", True, True, False),
        "dm_control/manipulation/lift_brick_vision": ("dm_control", True, True, False),
    }


def test_every_summary_is_json(cat):
    summaries = [cat.get(i).summary() for i in cat.ids()]
    text = json.dumps(summaries, allow_nan=False)
    assert json.loads(text)[0].keys() == {"id", "source", "description", "kwargs", "supports_pixels", "has_q_star"}
    lander = cat.get("LunarLander-v3").summary()["kwargs"]
    assert lander["gravity"] == {
        "type": "float",
        "default": -10.0,
        "description": lander["gravity"]["description"],
        "minimum": -11.99,
        "maximum": -0.01,
    }
    assert cat.get("dm_control/reacher/easy").summary()["kwargs"]["time_limit"]["default"] == 20.0
    assert cat.get("dm_control/manipulation/lift_brick_vision").summary()["kwargs"] == {}
    assert cat.get("dm_control/lqr/lqr_2_1").summary()["kwargs"] == {}  # no time limit at all


def test_allowlist_filters_ids_and_gets():
    cat = Catalog(["CartPole-v1", "dm_control/reacher/*"])
    assert cat.ids() == ["CartPole-v1", "dm_control/reacher/easy", "dm_control/reacher/hard"]
    for env_id in ["Pendulum-v1", "dm_control/cartpole/swingup"]:
        with pytest.raises(errors.UnknownEnv) as e:
            cat.get(env_id)
        assert e.value.extra == {"env_id": env_id}


def test_unregistered_ids_are_unknown():
    cat = Catalog(["*"])
    for env_id in ["Nope-v0", "dm_control/reacher/nope", "dm_control/reacher", "CartPole"]:
        with pytest.raises(errors.UnknownEnv):
            cat.get(env_id)


def test_a_module_named_in_the_id_is_never_imported(tmp_path, monkeypatch):
    (tmp_path / "catalog_probe_module.py").write_text(
        "import gymnasium\ngymnasium.register('Probe-v0', entry_point='gymnasium.envs.classic_control:CartPoleEnv')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(errors.UnknownEnv):
        Catalog(["*"]).get("catalog_probe_module:Probe-v0")
    assert "catalog_probe_module" not in sys.modules and "Probe-v0" not in gymnasium.registry


def test_operator_registered_ids_take_no_kwargs():
    cat = Catalog(["MountainCar-v0"])
    entry = cat.get("MountainCar-v0")
    assert cat.ids() == ["MountainCar-v0"]
    assert (entry.source, entry.kwargs, entry.heavy, entry.supports_pixels) == ("gymnasium", {}, False, True)
    assert entry.validate_kwargs({}) == {}
    with pytest.raises(errors.InvalidKwargs) as e:
        entry.validate_kwargs({"goal_velocity": 0.1})
    assert e.value.extra == {"field": "kwargs.goal_velocity"}
    assert episode_limit(entry.make({}, ObservationConfig())) == 200


def test_validate_kwargs_fills_defaults_and_normalises(cat):
    lander = cat.get("LunarLander-v3")
    assert lander.validate_kwargs({"gravity": -5}) == {
        "continuous": False,
        "gravity": -5.0,
        "enable_wind": False,
        "wind_power": 15.0,
        "turbulence_power": 1.5,
    }
    assert type(lander.validate_kwargs({"gravity": -5})["gravity"]) is float
    grid = cat.get("RobotGridWorld-v0").validate_kwargs({"walls": [(1, 1)], "start": []})
    assert grid["walls"] == [[1, 1]] and grid["start"] == [] and grid["goal"] == [9, 9]
    grid["walls"].append([5, 5])  # the resolved dict is a copy
    assert cat.get("RobotGridWorld-v0").validate_kwargs({})["walls"][-1] == [9, 6]


@pytest.mark.parametrize(
    "env_id, kwargs, field",
    [
        ("CartPole-v1", {"gravity": 9.8}, "gravity"),  # undeclared
        ("CartPole-v1", {"sutton_barto_reward": 1}, "sutton_barto_reward"),  # int is not bool
        ("Reacher-v5", {"frame_skip": True}, "frame_skip"),  # bool is not int
        ("Reacher-v5", {"frame_skip": 2.0}, "frame_skip"),  # float is not int
        ("Reacher-v5", {"frame_skip": 0}, "frame_skip"),  # below the minimum
        ("Reacher-v5", {"xml_file": "/etc/passwd"}, "xml_file"),  # real but undeclared
        ("LunarLander-v3", {"gravity": -12.0}, "gravity"),
        ("LunarLander-v3", {"gravity": float("nan")}, "gravity"),
        ("LunarLander-v3", {"wind_power": "strong"}, "wind_power"),
        ("RobotGridWorld-v0", {"walls": [[1, 2, 3]]}, "walls"),
        ("RobotGridWorld-v0", {"walls": [[1, -1]]}, "walls"),
        ("RobotGridWorld-v0", {"walls": "none"}, "walls"),
        ("RobotGridWorld-v0", {"start": [0, True]}, "start"),
        ("RobotGridWorld-v0", {"slip": 1.0}, "slip"),
        ("dm_control/reacher/easy", {"time_limit": 0}, "time_limit"),
    ],
)
def test_invalid_kwargs_name_their_field(cat, env_id, kwargs, field):
    with pytest.raises(errors.InvalidKwargs) as e:
        cat.get(env_id).validate_kwargs(kwargs)
    assert e.value.extra == {"field": f"kwargs.{field}"}


def test_choices_are_enforced():
    spec = KwargSpec("str", "a", "mode", choices=("a", "b"))
    assert spec.resolve("mode", "b") == "b"
    assert spec.to_json()["choices"] == ["a", "b"]
    with pytest.raises(errors.InvalidKwargs):
        spec.resolve("mode", "c")


def test_constructor_rejections_become_invalid_kwargs(cat):
    grid = cat.get("RobotGridWorld-v0")
    kwargs = grid.validate_kwargs({"rows": 5})  # the default walls fall outside a 5 x 5 grid
    with pytest.raises(errors.InvalidKwargs, match="walls"):
        grid.make(kwargs, ObservationConfig())


def test_make_applies_kwargs_and_time_limits(cat):
    grid = cat.get("RobotGridWorld-v0")
    env = grid.make(
        grid.validate_kwargs({"rows": 1, "cols": 4, "walls": [], "goal": [0, 3], "max_episode_steps": 2}),
        ObservationConfig(),
    )
    assert episode_limit(env) == 2 and env.reset(seed=0)[0].tolist() == [0.0, 0.0]
    assert env.step(2)[3] is False and env.step(2)[3] is True
    lander = cat.get("LunarLander-v3")
    env = lander.make(lander.validate_kwargs({"continuous": True}), ObservationConfig())
    assert env.action_space.shape == (2,) and episode_limit(env) == 1000
    assert episode_limit(cat.get("CartPole-v1").make({"sutton_barto_reward": False}, ObservationConfig())) == 500
    reacher = cat.get("dm_control/reacher/easy")
    assert episode_limit(reacher.make(reacher.validate_kwargs({"time_limit": 1.0}), ObservationConfig())) == 50


def test_made_envs_render_rgb_arrays_in_state_mode(cat):
    env = cat.get("CartPole-v1").make({"sutton_barto_reward": False}, ObservationConfig())
    env.reset(seed=0)
    assert env.render().shape == (400, 600, 3)


def test_make_partials_pickle_for_vector_workers(cat):
    for env_id, observation in [
        ("RobotGridWorld-v0", ObservationConfig()),
        ("dm_control/reacher/easy", ObservationConfig(mode="both", flatten=True)),
    ]:
        entry = cat.get(env_id)
        make = pickle.loads(pickle.dumps(functools.partial(entry.make, entry.validate_kwargs({}), observation)))
        assert isinstance(make.func.__self__, EnvEntry)
        env = make()
        obs, _ = env.reset(seed=0)
        assert obs in env.observation_space
        env.close()


def test_q_star_is_reachable_through_wrappers_and_vector_envs(cat):
    grid = cat.get("RobotGridWorld-v0")
    make = functools.partial(grid.make, grid.validate_kwargs({}), ObservationConfig(mode="both", frame_stack=2))
    single = make().get_wrapper_attr("q_star")(0.9)
    vector = SyncVectorEnv([make, make])
    results = vector.call("q_star", 0.9)
    assert len(results) == 2
    np.testing.assert_array_equal(results[1]["q"], single["q"])
    assert single["q"].shape == (86, 4) and single["observations"].dtype == np.float32
    vector.close()


def test_default_allowlist_patterns():
    assert "dm_control/*" in catalog.DEFAULT_ALLOWLIST
    assert set(PAPER_IDS) <= set(catalog.DEFAULT_ALLOWLIST)
