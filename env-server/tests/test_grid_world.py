from collections import Counter, deque

import gymnasium
import numpy as np
import pytest
from env_server.tasks import grid_world
from env_server.tasks.grid_world import RobotGridWorldEnv
from gymnasium.utils.env_checker import check_env

MOVES = {0: (-1, 0), 1: (1, 0), 2: (0, -1), 3: (0, 1)}


def test_env_checker_passes():
    check_env(gymnasium.make("RobotGridWorld-v0", render_mode="rgb_array", slip=0.2).unwrapped)


def test_default_layout_spaces_and_observation():
    env = RobotGridWorldEnv()
    assert env.action_space == gymnasium.spaces.Discrete(4)
    assert env.observation_space == gymnasium.spaces.Box(0.0, 1.0, (2,), np.float32)
    assert len(env.cells) == 100 - len(grid_world.DEFAULT_WALLS) == 86
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.tolist() == [0.0, 0.0] and info == {"cell": [0, 0]}
    obs, *_ = env.step(3)  # right
    np.testing.assert_allclose(obs, [0.0, 1 / 9])


def test_walls_and_border_keep_the_robot_in_place():
    env = RobotGridWorldEnv()
    env.reset()
    assert env.step(0)[4]["cell"] == [0, 0]  # up into the border
    assert env.step(2)[4]["cell"] == [0, 0]  # left into the border
    for _ in range(2):
        env.step(3)
    obs, reward, terminated, truncated, info = env.step(3)  # (0, 3) is a wall
    assert info["cell"] == [0, 2] and (reward, terminated, truncated) == (0.0, False, False)


def test_entering_the_goal_terminates_with_reward_one():
    env = RobotGridWorldEnv(rows=1, cols=3, walls=[], start=[0, 0], goal=[0, 2])
    env.reset()
    assert env.step(3)[1:4] == (0.0, False, False)
    obs, reward, terminated, truncated, _ = env.step(3)
    assert obs.tolist() == [0.0, 1.0] and (reward, terminated, truncated) == (1.0, True, False)


def test_time_limit_truncates():
    env = gymnasium.make("RobotGridWorld-v0", max_episode_steps=3)
    env.reset(seed=0)
    results = [env.step(0)[2:4] for _ in range(3)]
    assert results == [(False, False), (False, False), (False, True)]


def test_slip_takes_each_other_action_with_a_third_of_the_probability():
    env = RobotGridWorldEnv(rows=3, cols=3, walls=[], start=[1, 1], goal=[0, 0], slip=0.3)
    counts = Counter()
    env.reset(seed=1)
    for _ in range(6000):
        env.reset()
        counts[tuple(env.step(1)[4]["cell"])] += 1  # chose down
    freq = {cell: n / 6000 for cell, n in counts.items()}
    assert set(freq) == {(2, 1), (0, 1), (1, 0), (1, 2)}
    assert freq[(2, 1)] == pytest.approx(0.7, abs=0.03)
    for cell in [(0, 1), (1, 0), (1, 2)]:
        assert freq[cell] == pytest.approx(0.1, abs=0.02)


def test_seeds_reproduce_trajectories():
    def run(seed):
        env = RobotGridWorldEnv(start=[], slip=0.4)
        cells = [env.reset(seed=seed)[1]["cell"]]
        cells += [env.step(a)[4]["cell"] for a in [3, 1, 1, 3, 0, 2, 1, 1]]
        return cells

    assert run(5) == run(5)
    assert run(5) != run(6)


def test_random_start_is_a_free_non_goal_cell():
    env = RobotGridWorldEnv(start=[])
    free = {tuple(c) for c in env.cells.tolist()} - {(9, 9)}
    starts = {tuple(env.reset(seed=s)[1]["cell"]) for s in range(200)}
    assert starts <= free and len(starts) > 40


@pytest.mark.parametrize(
    "kwargs",
    [
        {"rows": 5},  # the default walls leave the 5 x 5 grid
        {"goal": [0, 3]},  # a wall
        {"start": [9, 9]},  # the goal
        {"start": [0, 3]},  # a wall
        {"slip": 1.0},
    ],
)
def test_bad_layouts_are_rejected(kwargs):
    with pytest.raises(ValueError):
        RobotGridWorldEnv(**kwargs)


def test_q_star_on_a_corridor_matches_hand_values():
    # Cells (0,0) (0,1) (0,2)=goal. V(0,1) = 1, V(0,0) = 0.9; a blocked move costs one discount.
    env = RobotGridWorldEnv(rows=1, cols=3, walls=[], start=[0, 0], goal=[0, 2])
    q = env.q_star(0.9)
    assert q["actions"] == ["up", "down", "left", "right"]
    assert q["cells"].tolist() == [[0, 0], [0, 1], [0, 2]] and q["cells"].dtype == np.int64
    assert q["terminal"].tolist() == [False, False, True]
    expected = [[0.81, 0.81, 0.81, 0.9], [0.9, 0.9, 0.81, 1.0], [0.0, 0.0, 0.0, 0.0]]
    np.testing.assert_allclose(q["q"], expected, atol=1e-9)
    assert q["q"].dtype == np.float64
    np.testing.assert_array_equal(q["observations"], np.array([[0, 0], [0, 0.5], [0, 1]], np.float32))


def test_q_star_with_slip_matches_the_closed_form():
    # (0,0) -> goal (0,1): with V = Q(right), Q(right) = (1-p) + p g V, Q(up) = p/3 + (1 - p/3) g V.
    p, g = 0.3, 0.9
    q = RobotGridWorldEnv(rows=1, cols=2, walls=[], start=[0, 0], goal=[0, 1], slip=p).q_star(g)["q"]
    v = (1 - p) / (1 - p * g)
    np.testing.assert_allclose(q[0], [p / 3 + (1 - p / 3) * g * v] * 3 + [v], atol=1e-9)


def _model(env):
    """Next cell for each (cell, action), written from the rules, independent of the env's tables."""
    free = {tuple(c) for c in env.cells.tolist()}
    nxt = {}
    for cell in free:
        for a, (dr, dc) in MOVES.items():
            target = (cell[0] + dr, cell[1] + dc)
            nxt[cell, a] = target if target in free else cell
    return nxt


@pytest.mark.parametrize("slip", [0.0, 0.25])
def test_q_star_satisfies_the_bellman_optimality_equation(slip):
    env = RobotGridWorldEnv(slip=slip)
    gamma = 0.9
    result = env.q_star(gamma)
    cells = [tuple(c) for c in result["cells"].tolist()]
    q = dict(zip(cells, result["q"]))
    goal = (9, 9)
    nxt = _model(env)
    residual = 0.0
    for cell in cells:
        if cell == goal:
            assert not q[cell].any()
            continue
        for a in range(4):
            backup = 0.0
            for b in range(4):
                prob = 1 - slip if a == b else slip / 3
                n = nxt[cell, b]
                backup += prob * (1.0 if n == goal else gamma * q[n].max())
            residual = max(residual, abs(backup - q[cell][a]))
    assert residual < 1e-9
    assert result["terminal"].sum() == 1 and cells[int(np.argmax(result["terminal"]))] == goal


def test_deterministic_q_star_is_gamma_to_the_shortest_path():
    env = RobotGridWorldEnv()
    nxt = _model(env)
    dist = {(9, 9): 0}
    queue = deque([(9, 9)])
    while queue:  # BFS backwards from the goal (moves are reversible on this grid)
        cell = queue.popleft()
        for a in range(4):
            n = nxt[cell, a]
            if n not in dist:
                dist[n] = dist[cell] + 1
                queue.append(n)
    result = env.q_star(0.9)
    for cell, row in zip(map(tuple, result["cells"].tolist()), result["q"]):
        if cell != (9, 9):
            assert row.max() == pytest.approx(0.9 ** (dist[cell] - 1), abs=1e-9)
    assert dist[(0, 0)] == 28


def test_q_star_observations_are_what_the_env_observes():
    result = RobotGridWorldEnv().q_star(0.5)
    for cell, obs in zip(result["cells"].tolist()[::7], result["observations"][::7]):
        if cell != [9, 9]:
            np.testing.assert_array_equal(RobotGridWorldEnv(start=cell).reset()[0], obs)


def test_q_star_rejects_gamma_outside_unit_interval():
    with pytest.raises(ValueError):
        RobotGridWorldEnv().q_star(1.0)


def test_render_draws_walls_goal_and_robot():
    env = RobotGridWorldEnv(render_mode="rgb_array")
    env.reset()
    frame = env.render()
    px = grid_world.CELL_PX
    assert frame.shape == (10 * px, 10 * px, 3) and frame.dtype == np.uint8
    assert tuple(frame[px // 2, px // 2]) == grid_world.COLORS["robot"]
    assert tuple(frame[px // 2, 3 * px + px // 2]) == grid_world.COLORS["wall"]
    assert tuple(frame[9 * px + 1, 9 * px + 1]) == grid_world.COLORS["goal"]
    assert tuple(frame[px // 2, px + px // 2]) == grid_world.COLORS["free"]
