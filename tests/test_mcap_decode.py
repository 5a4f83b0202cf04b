"""mcap_reader's bulk JSON decodes (its own kernel, pyarrow) give the columns json.loads gives,
message by message; the kernel, where it takes a batch, gives pyarrow's bit for bit."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from auvlog.ingest.mapping import load_mapping, parse_field_path
from auvlog.ingest.mcap_reader import Leaf, _leaves, _Topic

LOGS = Path(__file__).resolve().parents[1] / "sample_logs"


def _blob(payloads: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
    starts = np.cumsum([0] + [len(p) + 1 for p in payloads[:-1]]).astype(np.int64)
    return np.frombuffer(b"\n".join(payloads) + b"\n", np.uint8).copy(), starts


def _same(payloads: list[bytes], leaves: list[Leaf], bulk: bool = False,
          kernel_takes: bool = False) -> bool:
    """Assert the bulk decode equals json.loads per message (NaN where json.loads has none),
    whether pyarrow took the batch or (``bulk`` False) it fell back to json.loads, and that the
    kernel's columns, if it takes the batch (it must if ``kernel_takes``), are those bit for
    bit. Returns whether the kernel took it."""
    topic = _Topic("/t", "json", None, leaves, [], False, path="x.mcap")
    blob, starts = _blob(payloads)
    kernel = topic._fast(blob, starts, starts + [len(p) for p in payloads])
    assert kernel is not None or not kernel_takes
    slow = topic._python(payloads, leaves)
    if bulk:  # the batch must not fall back to json.loads
        topic._python = lambda *_: pytest.fail("fell back")  # type: ignore[method-assign]
    fast = topic._json(blob, starts, leaves)
    for leaf in leaves:
        a, b = fast[leaf], slow[leaf]
        bad = ~((a == b) | np.isnan(a) & np.isnan(b))  # pyarrow reads -0 as -0.0
        assert not bad.any(), (leaf, [payloads[j] for j in np.flatnonzero(bad)[:3]],
                               a[bad][:3], b[bad][:3])
        if kernel is not None:  # the same bits, -0.0 and NaN included
            assert kernel[leaf].tobytes() == a.tobytes(), (leaf, payloads, kernel[leaf], a)
    return kernel is not None


def test_bundled_mcap():
    mapping = load_mapping(LOGS / "field-test-2.map.toml")
    wanted: dict[str, list[Leaf]] = {}
    for ch in mapping.channels.values():
        wanted.setdefault(ch.topic, []).extend(_leaves(parse_field_path(ch.field_path)))
    payloads: dict[str, list[bytes]] = {}
    with (LOGS / "field-test-2.mcap").open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            payloads.setdefault(channel.topic, []).append(message.data)
    for topic, leaves in wanted.items():  # the first 2,000 of each: a test in a second
        _same(payloads[topic][:2000], leaves, bulk=True, kernel_takes=True)


LEAVES: list[Leaf] = [("a",), ("b", "c"), ("b", "d"), ("v", 0), ("v", 2), ("m", 1, "x")]


def test_nulls_missing_short_arrays_pretty_and_odd_messages():
    plain = [b'{"a": 1.5, "b": {"c": -2, "d": 3e2}, "v": [1, 2, 3], "m": [{}, {"x": 0.1}]}',
             b'{"a": null, "b": null, "v": [1], "m": null}',  # nulls, a short array
             b'{"z": {"a": 5}, "v": [], "b": {}}',  # missing fields, empty containers
             b'{"a": -0, "b": {"c": -0.0, "d": 0e5}, "v": [-0.0, 0, 1E-3]}',  # zeros' signs
             b'{"a": 0.30000000000000004, "b": {"c": 12345678901234567890, "d": 1e400}}',
             b'{"a": 5e-324, "b": {"c": 9007199254740993, "d": 123456789.123456789e-5}}',
             b'{"a": 1, "a": 2, "s": "x,\\"}\\\\ \\u00e9", "t": [true, false, null]}',
             json.dumps({"a": 7.25, "b": {"c": 1, "d": 2}, "v": [4, 5, 6]}, indent=2).encode(),
             b"null"]
    odd = [b'{"a": "1.5"}', b'{"a": true}', b'{"b": {"c": [1]}}', b'{"b": 5}', b'[1, 2]',
           b'{"\\u0061": 3}', b'{"a": NaN}', b'{"a": Infinity}', b'{"a": 01}', b'{"a": 1.}',
           b'{"a": 1}x', b'{"a": 1,}', b'', b'{"a": 1', b'{"s": "\xc3\xa9", "a": 2}',
           b'{"s": "\xff", "a": 2}', b'{"a": [' * 100 + b']' * 100 + b'}', b'{"a": +1}',
           b'{"a": .5}', b'{"a": -}', b'{"a": 1e}', b'{"v": [1, 2, "3"]}', b'3',
           b'{"s": "\\q", "a": 1}', b'{"s": "\\u12", "a": 1}', b'{"a": nul}', b'{"a": tru}']
    _same(plain, LEAVES)
    scalars: list[Leaf] = [("a",), ("b", "c"), ("b", "d")]
    _same([plain[k] for k in (0, 1, 2, 5, 7)], scalars, bulk=True)  # pyarrow takes these
    _same([plain[k] for k in (0, 1, 2, 7)], scalars, bulk=True, kernel_takes=True)
    for message in odd:  # each beside plain ones: the batch falls back to json.loads
        assert not _same([*plain[:2], message, *plain[:2]], LEAVES), message
    # the kernel leaves -0, 20 digits, 1e400, 5e-324, "a" twice and a top-level null to the others
    assert [_same([m], LEAVES) for m in plain] == [True] * 3 + [False] * 4 + [True, False]


def test_conflicting_leaves_fall_back():
    leaves: list[Leaf] = [("a",), ("a", "b"), ("v", 0), ("v", "x")]
    _same([b'{"a": 1, "v": [2]}', b'{"a": {"b": 3}, "v": {"x": 4}}'], leaves)


def _value(rng: random.Random, depth: int) -> object:
    k = rng.randrange(9 if depth < 3 else 6)
    if k == 0:
        return None
    if k == 1:
        return rng.random() * 10 ** rng.randint(-30, 30) * rng.choice([-1, 1])
    if k == 2:
        return rng.randint(-2**70, 2**70) if rng.random() < 0.2 else rng.randint(-999, 999)
    if k == 3:
        return round(rng.uniform(-1e4, 1e4), rng.randint(0, 8))
    if k == 4:
        return rng.choice(["", "a,b", 'q"}', "\\", "\u00e9", True, False])
    if k == 5:
        return 0.0 * rng.choice([-1, 1])
    if k in (6, 7):
        return {rng.choice("abcdmvx"): _value(rng, depth + 1) for _ in range(rng.randint(0, 4))}
    return [_value(rng, depth + 1) for _ in range(rng.randint(0, 4))]


def test_random_messages_agree_with_json_loads():
    rng = random.Random(20261217)
    payloads = []
    for _ in range(3000):
        obj = {key: _value(rng, 0) for key in rng.sample("abvmz", rng.randint(0, 5))}
        text = json.dumps(obj, indent=rng.choice([None, None, 1]),
                          ensure_ascii=rng.random() < 0.8).encode()
        if rng.random() < 0.1:  # damage a byte
            at = rng.randrange(len(text))
            text = text[:at] + bytes([rng.randrange(256)]) + text[at + 1:]
        payloads.append(text)
    for k in range(0, len(payloads), 100):  # batches of 100: some clean, some not
        _same(payloads[k:k + 100], LEAVES)
    taken = sum(_same([p], LEAVES) for p in payloads[:1000])  # one at a time
    assert 100 < taken < 900


def test_full_precision_numbers_bit_for_bit():
    """Shortest round-trip reprs (up to 17 digits, json.dumps' own) of doubles over the whole
    normal range, and 18-digit mantissas: the kernel takes them all (Eisel-Lemire beyond
    Clinger's fast path) and gives pyarrow's and json.loads' bits."""
    rng = np.random.default_rng(20261218)
    x = rng.integers(1, 2**63, 20_000, dtype=np.uint64).view(np.float64)
    x = x[np.isfinite(x) & (np.abs(x) >= np.finfo(float).tiny)]
    mant = rng.integers(10**17, 10**18, len(x))
    texts = [repr(v) if k % 2 else f"{m}e{k % 80 - 60}"
             for k, (v, m) in enumerate(zip(x.tolist(), mant.tolist(), strict=True))]
    payloads = [f'{{"a": {a}, "b": {{"c": {b}, "d": {c}}}}}'.encode()
                for a, b, c in zip(texts[0::3], texts[1::3], texts[2::3], strict=False)]
    _same(payloads, [("a",), ("b", "c"), ("b", "d")], bulk=True, kernel_takes=True)
