from collections import OrderedDict

import numpy as np
import pytest
from env_server import errors, spaces
from gymnasium import spaces as S
from gymnasium.vector.utils import batch_space

ALL_KINDS = [
    S.Discrete(4),
    S.Discrete(3, start=-1),
    S.Box(-1.0, 1.0, (3,), np.float32),
    S.Box(np.array([-np.inf, 0.0]), np.array([np.inf, 2.0]), (2,), np.float64),
    S.Box(0, 255, (8, 8, 3), np.uint8),
    S.Box(-2, 5, (), np.int64),
    S.MultiDiscrete([2, 3, 4]),
    S.MultiDiscrete(np.array([[2, 3], [4, 5]]), start=np.array([[1, 0], [-1, 2]]), dtype=np.int32),
    S.MultiBinary(5),
    S.MultiBinary([2, 3]),
    S.Dict(OrderedDict(zeta=S.Discrete(2), alpha=S.Box(0.0, 1.0, (2,)))),
    S.Tuple([S.Discrete(2), S.Tuple([S.MultiBinary(2), S.Box(-1.0, 1.0, (1,))])]),
]


@pytest.mark.parametrize("space", ALL_KINDS, ids=repr)
def test_round_trip_gives_an_equal_space(space):
    back = spaces.from_json(spaces.to_json(space))
    assert back == space
    if isinstance(space, S.Dict):
        assert list(back.keys()) == list(space.keys())


def test_box_bounds_have_full_shape_and_infinities():
    obj = spaces.to_json(S.Box(-np.inf, 1.0, (2, 2), np.float32))
    assert obj["low"] == {"dtype": "float32", "shape": [2, 2], "data": ["-inf"] * 4}
    assert obj["high"]["data"] == [1.0] * 4


def test_dict_keeps_key_order():
    obj = spaces.to_json(S.Dict(OrderedDict(b=S.Discrete(2), a=S.Discrete(3))))
    assert list(obj["spaces"]) == ["b", "a"]


@pytest.mark.parametrize("space", ALL_KINDS, ids=repr)
@pytest.mark.parametrize("batch", [None, 3])
def test_values_encode_and_decode_back(space, batch):
    space = space if batch is None else batch_space(space, batch)
    space.seed(1)
    decode = spaces.decoder(space)
    for encoding in ("json", "base64"):
        value = space.sample()
        back = decode(spaces.encoder(space, encoding)(value), "action")
        assert space.contains(back)
        assert _same(back, value)


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return np.array_equal(a, b)


def test_batched_discrete_is_an_int64_tensor():
    value = spaces.encoder(batch_space(S.Discrete(3), 4))(np.array([0, 1, 2, 0]))
    assert value == {"dtype": "int64", "shape": [4], "data": [0, 1, 2, 0]}


def test_plain_json_where_a_tensor_is_expected():
    box = S.Box(-1.0, 1.0, (2, 2), np.float32)
    value = spaces.decoder(box)([[0.5, 1], [0, -1.0]], "action")
    assert value.dtype == np.float32 and value.shape == (2, 2)
    scalar = spaces.decoder(S.Box(-1.0, 1.0, (), np.float64))(0.25, "action")
    assert scalar.shape == () and scalar == 0.25
    assert spaces.decoder(S.MultiDiscrete([2, 3]))([1, 2], "action").dtype == np.int64


def test_tensor_widths_are_cast_to_the_space_dtype():
    box = S.Box(-1.0, 1.0, (2,), np.float32)
    value = spaces.decoder(box)({"dtype": "float64", "shape": [2], "data": [0.5, 1]}, "a")
    assert value.dtype == np.float32


def _error(space, obj, field="action"):
    with pytest.raises(errors.InvalidAction) as e:
        spaces.decoder(space)(obj, field)
    body = e.value.body()
    assert body["code"] == "invalid_action" and body["status"] == 422
    return body


TUPLE = S.Tuple([S.Discrete(2), S.Box(-1.0, 1.0, (3,), np.float32)])
NESTED = S.Dict(OrderedDict(arm=S.Box(-1.0, 1.0, (2,), np.float32), grip=S.Discrete(2)))


@pytest.mark.parametrize(
    "space, obj, field, reason, value",
    [
        (S.Discrete(2), 1.0, "action", "wrong_type", 1.0),
        (S.Discrete(2), True, "action", "wrong_type", True),
        (S.Discrete(2), "1", "action", "wrong_type", "1"),
        (S.Discrete(2), 2, "action", "out_of_bounds", 2),
        (S.Discrete(3, start=-1), -2, "action", "out_of_bounds", -2),
        (TUPLE, [0, [0.0, 3.5, 0.0]], "action[1][1]", "out_of_bounds", 3.5),
        (TUPLE, [0, [0.0, 0.5]], "action[1]", "wrong_shape", [0.0, 0.5]),
        (TUPLE, [0], "action", "wrong_shape", [0]),
        (TUPLE, {"0": 1}, "action", "wrong_type", {"0": 1}),
        (TUPLE, [0, [0.0, "nan", 0.0]], "action[1][1]", "not_finite", "nan"),
        (TUPLE, [0, [0.0, "inf", 0.0]], "action[1][1]", "not_finite", "inf"),
        (TUPLE, [0, [0.0, None, 0.0]], "action[1][1]", "wrong_type", None),
        (TUPLE, [0, [[0.0], [1.0, 2.0], 0.0]], "action[1]", "wrong_shape", [[0.0], [1.0, 2.0], 0.0]),
        (NESTED, {"arm": [0, 0]}, "action.grip", "wrong_shape", None),
        (NESTED, {"arm": [0, 0], "grip": 1, "x": 1}, "action.x", "wrong_shape", 1),
        (NESTED, {"arm": [0, -2], "grip": 1}, "action.arm[1]", "out_of_bounds", -2.0),
        (NESTED, [0, 0], "action", "wrong_type", [0, 0]),
        (S.MultiDiscrete([2, 3]), [1, 3], "action[1]", "out_of_bounds", 3),
        (S.MultiDiscrete([2, 3]), [1, 1.0], "action[1]", "wrong_type", 1.0),
        (S.MultiDiscrete([2, 3]), [1, -1], "action[1]", "out_of_bounds", -1),
        (S.MultiBinary(3), [0, 1, 2], "action[2]", "out_of_bounds", 2),
        (S.MultiBinary(3), [0, 1, True], "action[2]", "wrong_type", True),
        (S.Box(-1.0, 1.0, (2, 2)), [[0, 0], [0, 5]], "action[1][1]", "out_of_bounds", 5.0),
        (S.Box(-1.0, 1.0, (1,)), 0.5, "action", "wrong_shape", 0.5),
    ],
)
def test_invalid_actions(space, obj, field, reason, value):
    body = _error(space, obj)
    assert (body["field"], body["reason"], body["value"]) == (field, reason, value)
    assert isinstance(body["space"], dict) and "type" in body["space"]


def test_out_of_bounds_detail_names_the_bound():
    body = _error(TUPLE, [0, [0.0, 3.5, 0.0]])
    assert body["detail"] == "action[1][1] = 3.5 is above the high 1.0"
    assert body["space"] == spaces.to_json(TUPLE.spaces[1])


def test_tensor_of_wrong_kind_or_shape():
    box = S.Box(-1.0, 1.0, (2,), np.float32)
    assert _error(box, {"dtype": "float32", "shape": [3], "data": [0, 0, 0]})["reason"] == ("wrong_shape")
    ints = S.MultiDiscrete([2, 2])
    assert _error(ints, {"dtype": "float32", "shape": [2], "data": [0, 1]})["reason"] == ("wrong_type")


def test_malformed_tensor_in_an_action_is_an_invalid_request():
    with pytest.raises(errors.InvalidRequest) as e:
        spaces.decoder(S.Box(-1.0, 1.0, (2,)))({"dtype": "float32", "shape": [2]}, "action")
    assert e.value.extra["field"] == "action"


def test_deeply_nested_lists_are_wrong_shape():
    deep = 0.0
    for _ in range(1000):
        deep = [deep]
    assert _error(S.Box(-1.0, 1.0, (1,)), deep)["reason"] == "wrong_shape"
