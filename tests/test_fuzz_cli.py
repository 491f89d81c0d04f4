"""Fuzzing ``rpo validate`` with mutations of the shipped tasks: never a traceback.

Byte mutations (flips, insertions of random and special bytes, deletions, truncation,
invalid UTF-8) and YAML-structure mutations (deleted keys, values of another type, NaN,
inf, huge and negative numbers, wrong nesting, random unicode, unknown keys, ``--set``
overrides) of ``tasks/*.yaml``, seeded with ``numpy.random.default_rng``. Each case runs
``rpo validate`` in-process (``rpo_framework.cli.main``); it must return 0 or 2, and a 2
must be one ``error:`` message. Any exception escaping ``main`` fails the test with the
case that raised it.
"""

from __future__ import annotations

import copy
import traceback
from pathlib import Path

import numpy as np
import pytest
import yaml

from rpo_framework.cli import main

ROOT = Path(__file__).resolve().parents[1]
TASKS = sorted((ROOT / "tasks").glob("*.yaml"))
TEXTS = {p.name: p.read_bytes() for p in TASKS}
DATA = {name: yaml.safe_load(text) for name, text in TEXTS.items()}

SPECIAL_BYTES = [b"\x00", b"\xff", b"\xc3", b"\xe2\x82", b"\t", b"\r", b"\n", b":", b"-", b"[", b"]", b"{", b"}",
                 b"&a", b"*a", b"!!", b"!!python/object:os.system", b"|", b">", b"#", b"'", b'"', b"%YAML 1.1\n",
                 b"---\n", b"...\n", b"<<: ", b"? ", b".nan", b".inf", b"-.inf", b"1e999", b"1" + b"0" * 400,
                 "\u2028".encode(), "\U0001f600".encode(), b"\xef\xbb\xbf"]


def random_unicode(rng: np.random.Generator, n: int | None = None) -> str:
    n = int(rng.integers(0, 20)) if n is None else n
    ranges = [(0x20, 0x7f), (0x0, 0x20), (0xa0, 0x2000), (0x2000, 0x3000), (0x4e00, 0x4f00), (0x1f600, 0x1f650),
              (0xfff0, 0x10000)]
    out = []
    for _ in range(n):
        lo, hi = ranges[int(rng.integers(len(ranges)))]
        out.append(chr(int(rng.integers(lo, hi))))
    return "".join(out)


def random_value(rng: np.random.Generator, depth: int = 0):
    kind = int(rng.integers(14 if depth < 2 else 11))
    return [
        lambda: float("nan"), lambda: float("inf"), lambda: float("-inf"), lambda: 1e308, lambda: -1e308,
        lambda: 10**int(rng.integers(20, 400)), lambda: -int(rng.integers(1, 10**6)), lambda: float(rng.normal() * 100),
        lambda: random_unicode(rng), lambda: bool(rng.integers(2)), lambda: None,
        lambda: [random_value(rng, depth + 1) for _ in range(int(rng.integers(0, 5)))],
        lambda: {random_unicode(rng, 3) or "k": random_value(rng, depth + 1) for _ in range(int(rng.integers(0, 3)))},
        lambda: [float(x) for x in rng.uniform(-1, 1, int(rng.integers(1, 5)))],
    ][kind]()


def paths(node, prefix=()):
    """Every (path, value) of a YAML tree."""
    yield prefix, node
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        yield from paths(v, (*prefix, k))


def get(node, path):
    for k in path:
        node = node[k]
    return node


def mutate_structure(data: dict, rng: np.random.Generator) -> dict:
    data = copy.deepcopy(data)
    for _ in range(int(rng.integers(1, 4))):
        all_paths = [p for p, _ in paths(data) if p]
        if not all_paths:
            break
        path = all_paths[int(rng.integers(len(all_paths)))]
        parent, key = get(data, path[:-1]), path[-1]
        value = parent[key]
        op = int(rng.integers(9))
        if op == 0:  # delete the key / item
            del parent[key]
        elif op == 1:  # a value of another type
            parent[key] = random_value(rng)
        elif op == 2:  # a number that is not finite, huge or negative
            parent[key] = [float("nan"), float("inf"), -float("inf"), 1e300, -1.0, -1e9, 10**500, 0, 0.0][int(rng.integers(9))]
        elif op == 3:  # wrong nesting: wrapped in a list or a mapping, or unwrapped
            parent[key] = [value] if rng.integers(2) else {"value": value}
            if isinstance(value, (list, dict)) and value and rng.integers(2):
                parent[key] = next(iter(value.values())) if isinstance(value, dict) else value[0]
        elif op == 4:  # random unicode
            parent[key] = random_unicode(rng, int(rng.integers(0, 50)))
        elif op == 5 and isinstance(parent, dict):  # an unknown key beside it
            parent[random_unicode(rng, 5) or "x"] = random_value(rng)
        elif op == 6 and isinstance(value, list) and value:  # a list too long or too short
            parent[key] = value * int(rng.integers(2, 5)) if rng.integers(2) else value[:-1]
        elif op == 7 and isinstance(value, (int, float)) and not isinstance(value, bool):  # scaled absurdly
            parent[key] = value * float(10.0 ** rng.integers(-8, 9)) * (-1 if rng.integers(4) == 0 else 1)
        else:  # every number in the subtree replaced by a non-finite one
            for p, v in list(paths(value)):
                if p and isinstance(v, float):
                    get(value, p[:-1])[p[-1]] = float("nan")
    return data


def mutate_bytes(text: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(text)
    for _ in range(int(rng.integers(1, 6))):
        op = int(rng.integers(6))
        i = int(rng.integers(0, len(b) + 1))
        if op == 0 and b:  # flip a byte
            b[min(i, len(b) - 1)] = int(rng.integers(256))
        elif op == 1:  # insert random bytes
            b[i:i] = rng.bytes(int(rng.integers(1, 16)))
        elif op == 2:  # insert a byte sequence YAML or UTF-8 cares about
            b[i:i] = SPECIAL_BYTES[int(rng.integers(len(SPECIAL_BYTES)))]
        elif op == 3:  # delete a range
            del b[i:i + int(rng.integers(1, 40))]
        elif op == 4:  # truncate
            del b[i:]
        else:  # duplicate a chunk
            j = int(rng.integers(0, len(b) + 1))
            b[j:j] = b[i:i + int(rng.integers(1, 80))]
    return bytes(b)


def random_set(rng: np.random.Generator, data: dict) -> str:
    all_paths = [p for p, _ in paths(data) if p]
    path = all_paths[int(rng.integers(len(all_paths)))]
    key = ".".join(str(k) for k in path)
    value = [".nan", ".inf", "-1", "1e999", "[1, 2", "{a: 1}", "&a [*a]", "[" * 80 + "]" * 80, random_unicode(rng),
             "!!python/object/apply:os.system [echo]", "1" + "0" * 400, "", "null", "[.nan, 0.1, 0.1]"][int(rng.integers(14))]
    return f"{key}={value}" if rng.integers(8) else key  # sometimes no '='


def run_validate(path: Path, extra: list[str], capsys, case: str) -> tuple[int, str, str]:
    try:
        code = main(["validate", str(path), *extra])
    except SystemExit as exc:  # allowed, but it must carry 0 or 2 too
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        pytest.fail(f"{case}: an exception escaped rpo validate:\n{traceback.format_exc()}")
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def check(code: int, out: str, err: str, case: str) -> None:
    assert code in (0, 2), f"{case}: exit {code}\n{out}\n{err}"
    assert "Traceback" not in out + err, f"{case}:\n{err}"
    if code == 2:
        assert err.startswith("error: ") and err.count("\nerror: ") == 0 and not out, f"{case}:\n{out}\n{err}"
    else:
        assert "valid task" in out, f"{case}:\n{out}\n{err}"


BYTE_CASES = 200
STRUCTURE_CASES = 200


def test_shipped_tasks_are_valid(capsys):
    for p in TASKS:
        check(*run_validate(p, [], capsys, p.name), p.name)


def test_fuzz_bytes(tmp_path, capsys):
    rng = np.random.default_rng(20240611)
    codes = []
    for n in range(BYTE_CASES):
        name = list(TEXTS)[int(rng.integers(len(TEXTS)))]
        path = tmp_path / "task.yaml"
        path.write_bytes(mutate_bytes(TEXTS[name], rng))
        case = f"byte case {n} of {name}"
        code, out, err = run_validate(path, [], capsys, case)
        check(code, out, err, case)
        codes.append(code)
    assert codes.count(2) > BYTE_CASES // 4  # the mutations do break files


def test_fuzz_structure(tmp_path, capsys):
    rng = np.random.default_rng(7)
    codes = []
    for n in range(STRUCTURE_CASES):
        name = list(DATA)[int(rng.integers(len(DATA)))]
        data = mutate_structure(DATA[name], rng)
        extra = [a for _ in range(int(rng.integers(0, 3))) for a in ("--set", random_set(rng, DATA[name]))]
        path = tmp_path / "task.yaml"
        path.write_text(yaml.safe_dump(data, allow_unicode=bool(rng.integers(2))))
        case = f"structure case {n} of {name} (--set {extra[1::2]})"
        code, out, err = run_validate(path, extra, capsys, case)
        check(code, out, err, case)
        codes.append(code)
    assert codes.count(2) > STRUCTURE_CASES // 2 and codes.count(0) > 0, codes  # both outcomes happen
