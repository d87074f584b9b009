"""Seeded mutators of the fuzz suite: broken versions of the seed inputs.

Every mutator is a function ``(seed, rng, param) -> files`` that returns the
seed's files (relative path -> bytes) with one defect, drawn from
``rng`` (a :class:`numpy.random.Generator`); ``param`` pins the variant (a
string, ``""`` = drawn from ``rng``), so a case is replayed exactly and the
regression examples name the defect of the issue they reproduce. The
special-file and output-path cases (FIFOs, outputs that equal, contain or
lie below an input) change the layout of the case, not the bytes: they are
in :data:`LAYOUTS` and built by :mod:`tests.fuzz.contract`.

:data:`MUTATIONS` maps each name to a :class:`Mutation` with its class (the
summary rows of ``benchmarks/fuzz_cli.py``) and the seed kinds it applies to.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tests.fuzz.seeds import Seed, bag_metadata, ros2_bag_bytes, seed_arrays

SPECIAL_NUMBERS = (
    "NaN",
    "nan",
    "Inf",
    "-Inf",
    "inf",
    "1e308",
    "-1e308",
    "1.8e308",
    "1e999",
    "-1e999",
    "123456789012345678901234567890",
    "1e-320",
    "-0",
    "0x1p3",
    "1,5",
    "--1",
    "nan(1)",
    "+.e",
    "٣".encode().decode("latin-1"),
)
"""Replacement numbers: non-finite, huge, subnormal, and texts that are no numbers.

Text mutators work on Latin-1 decoded lines, so the last one is the UTF-8 bytes of an
Arabic-Indic digit three."""

SPECIAL_STAMPS = (
    "1.8e308",
    "1.7e308",
    "1e308",
    "1e300",
    "-1e308",
    "1e12",
    "nan",
    "inf",
    "-0",
    "1e-300",
)

Files = dict[str, bytes]
MutatorFn = Callable[[Seed, np.random.Generator, str], Files]


@dataclass(frozen=True, slots=True, kw_only=True)
class Mutation:
    """A named mutator: what it breaks and which seeds it applies to."""

    name: str
    cls: str
    kinds: frozenset[str]
    fn: MutatorFn | None = None
    commands: frozenset[str] | None = None
    """Commands it is meant for (None: all); layouts that need an output path."""
    seeds: frozenset[str] | None = None
    """Seeds it applies to (None: every seed of ``kinds``)."""

    def applies(self, seed: Seed, command: str) -> bool:
        """True if this mutation can be applied to ``seed`` for ``command``."""
        return (
            seed.kind in self.kinds
            and (self.seeds is None or seed.name in self.seeds)
            and (self.commands is None or command in self.commands)
        )


def _pick(rng: np.random.Generator, options, param: str):
    if param:
        return param
    return options[int(rng.integers(len(options)))]


# ---------------------------------------------------------------------------
# text logs


class _Text:
    """A text log as lines (Latin-1 decoded, so every byte survives) with its layout."""

    def __init__(self, seed: Seed, data: bytes | None = None) -> None:
        raw = seed.files[seed.main] if data is None else data
        self.fmt = seed.text_format
        self.lines = raw.decode("latin-1").splitlines(keepends=True)
        mark = "%" if self.fmt == "exc" else "#"
        self.head = [i for i, s in enumerate(self.lines) if s.startswith(mark)]
        self.data = [
            i for i, s in enumerate(self.lines) if s.strip() and not s.startswith(mark)
        ]
        self.tcol = 0 if self.fmt == "exc" else 1
        if self.fmt == "exc":
            cols = next(
                (
                    s.split(":", 1)[1].split()
                    for s in self.lines
                    if s.startswith("% columns:")
                ),
                None,
            )
            self.columns = cols or []
        else:
            self.columns = []

    def bytes(self) -> bytes:
        return "".join(self.lines).encode("latin-1")

    def tokens(self, i: int) -> list[str]:
        return self.lines[i].split()

    def set_tokens(self, i: int, toks: list[str]) -> None:
        self.lines[i] = " ".join(toks) + "\n"

    def value_cols(self, i: int, what: str) -> list[int]:
        """Token indices of the wrench ("w"), joints ("q") or reference ("qr")."""
        toks = self.tokens(i)
        if self.fmt == "plog":
            sig = toks[0] if toks else ""
            want = {"w": "force", "q": "joints", "qr": ""}[what]
            return list(range(2, len(toks))) if sig == want else []
        names = {
            "w": ["fx", "fy", "fz", "mx", "my", "mz"],
            "q": [f"q{k}" for k in range(1, 7)],
            "qr": [f"qr{k}" for k in range(1, 7)],
        }[what]
        return [self.columns.index(n) for n in names if n in self.columns]


def _t_truncate(seed, rng, param):
    data = seed.files[seed.main]
    cut = int(param) if param else int(rng.integers(0, len(data)))
    return {seed.main: data[:cut]}


def _t_truncate_line(seed, rng, param):
    """Cut inside the last data line (the logger stopped mid-write)."""
    t = _Text(seed)
    last = t.lines[t.data[-1]]
    keep = int(rng.integers(1, max(2, len(last.rstrip("\n")))))
    t.lines[t.data[-1]] = last[:keep]
    del t.lines[t.data[-1] + 1 :]
    return {seed.main: t.bytes()}


def _byte_flip(seed, rng, param, *, target: str | None = None):
    name = target or seed.main
    data = bytearray(seed.files[name])
    n = int(param) if param else int(rng.integers(1, 9))
    for _ in range(n):
        pos = int(rng.integers(0, len(data)))
        data[pos] ^= int(rng.integers(1, 256))
    return {**seed.files, name: bytes(data)}


def _t_byte_flip_header(seed, rng, param):
    data = bytearray(seed.files[seed.main])
    for _ in range(int(rng.integers(1, 4))):
        pos = int(rng.integers(0, min(400, len(data))))
        data[pos] ^= int(rng.integers(1, 256))
    return {seed.main: bytes(data)}


def _t_shuffle(seed, rng, param):
    t = _Text(seed)
    mode = _pick(rng, ("swap", "block", "all"), param)
    idx = t.data
    if mode == "swap":
        a, b = (int(x) for x in rng.choice(len(idx), 2, replace=False))
        t.lines[idx[a]], t.lines[idx[b]] = t.lines[idx[b]], t.lines[idx[a]]
    else:
        lo = 0 if mode == "all" else int(rng.integers(0, len(idx) - 20))
        hi = len(idx) if mode == "all" else lo + 20
        block = [t.lines[idx[k]] for k in range(lo, hi)]
        order = rng.permutation(len(block))
        for k, o in zip(range(lo, hi), order, strict=True):
            t.lines[idx[k]] = block[int(o)]
    return {seed.main: t.bytes()}


def _t_duplicate(seed, rng, param):
    t = _Text(seed)
    i = t.data[int(rng.integers(len(t.data)))]
    n = int(rng.integers(1, 4))
    t.lines[i : i + 1] = [t.lines[i]] * (n + 1)
    return {seed.main: t.bytes()}


def _t_delete(seed, rng, param):
    t = _Text(seed)
    mode = _pick(rng, ("data", "block", "header"), param)
    if mode == "header":
        i = t.head[int(rng.integers(len(t.head)))]
        del t.lines[i]
    elif mode == "data":
        del t.lines[t.data[int(rng.integers(len(t.data)))]]
    else:
        lo = int(rng.integers(0, len(t.data) - 60))
        n = int(rng.integers(2, 60))
        for i in sorted(t.data[lo : lo + n], reverse=True):
            del t.lines[i]
    return {seed.main: t.bytes()}


def _t_column_add(seed, rng, param):
    t = _Text(seed)
    mode = _pick(rng, ("one", "all", "header"), param)
    if mode == "header" and t.fmt == "exc":
        for i in t.head:
            if t.lines[i].startswith("% columns:"):
                t.lines[i] = t.lines[i].rstrip("\r\n") + " extra\n"
        mode = "all"
    rows = t.data if mode == "all" else [t.data[int(rng.integers(len(t.data)))]]
    for i in rows:
        toks = t.tokens(i)
        toks.insert(int(rng.integers(1, len(toks) + 1)), "0.5")
        t.set_tokens(i, toks)
    return {seed.main: t.bytes()}


def _t_column_remove(seed, rng, param):
    t = _Text(seed)
    mode = _pick(rng, ("one", "all", "header"), param)
    if mode == "header" and t.fmt == "exc":
        for i in t.head:
            if t.lines[i].startswith("% columns:"):
                cols = t.lines[i].split(":", 1)[1].split()
                del cols[int(rng.integers(len(cols)))]
                t.lines[i] = "% columns: " + " ".join(cols) + "\n"
        return {seed.main: t.bytes()}
    rows = t.data if mode == "all" else [t.data[int(rng.integers(len(t.data)))]]
    col = int(rng.integers(0, 7))
    for i in rows:
        toks = t.tokens(i)
        if len(toks) > 1:
            del toks[min(col, len(toks) - 1)]
        t.set_tokens(i, toks)
    return {seed.main: t.bytes()}


def _t_numbers(seed, rng, param):
    """Replace a few data cells (not the time) by special numbers or non-numbers."""
    t = _Text(seed)
    for _ in range(int(rng.integers(1, 6))):
        i = t.data[int(rng.integers(len(t.data)))]
        toks = t.tokens(i)
        first = t.tcol + 1
        if len(toks) <= first:
            continue
        k = int(rng.integers(first, len(toks)))
        toks[k] = _pick(rng, SPECIAL_NUMBERS, param)
        t.set_tokens(i, toks)
    return {seed.main: t.bytes()}


def _t_column_value(seed, rng, param):
    """Set a whole wrench or joint column (every row) to one special number."""
    t = _Text(seed)
    value = _pick(rng, ("NaN", "Inf", "1e308", "-1e308", "0", "1e30"), param)
    what = "w" if rng.random() < 0.6 else "q"
    j = int(rng.integers(0, 6))
    for i in t.data:
        cols = t.value_cols(i, what)
        if len(cols) > j:
            toks = t.tokens(i)
            toks[cols[j]] = value
            t.set_tokens(i, toks)
    return {seed.main: t.bytes()}


def _t_force_value(seed, rng, param):
    """One force value (``param``, default 1e308) in one row (the issue's garbage)."""
    t = _Text(seed)
    rows = [i for i in t.data if t.value_cols(i, "w")]
    i = rows[int(rng.integers(len(rows)))]
    toks = t.tokens(i)
    toks[t.value_cols(i, "w")[int(rng.integers(3))]] = param or "1e308"
    t.set_tokens(i, toks)
    return {seed.main: t.bytes()}


def _stamp(t: _Text, i: int) -> float:
    return float(t.tokens(i)[t.tcol])


def _set_stamp(t: _Text, i: int, value: str) -> None:
    toks = t.tokens(i)
    toks[t.tcol] = value
    t.set_tokens(i, toks)


def _t_time_reverse(seed, rng, param):
    """Data lines in reverse time order (the header stays first).

    ``param`` ``xN`` repeats the reversed data N times (a bigger input: the
    cost of a one-run-per-sample split grows with the square of it).
    """
    t = _Text(seed)
    rows = [t.lines[i] for i in t.data]
    for i, line in zip(t.data, reversed(rows), strict=True):
        t.lines[i] = line
    if param.startswith("x"):
        block = [t.lines[i] for i in t.data]
        if not block[-1].endswith("\n"):
            block[-1] += "\n"
        t.lines += block * (int(param[1:]) - 1)
    return {seed.main: t.bytes()}


def _t_time_offset(seed, rng, param):
    """Every stamp offset by ``param`` seconds (default 1e12)."""
    t = _Text(seed)
    off = (
        float(param)
        if param
        else float(_pick(rng, ("1e12", "1e9", "-1e12", "1e15"), ""))
    )
    for i in t.data:
        _set_stamp(t, i, repr(_stamp(t, i) + off))
    return {seed.main: t.bytes()}


def _t_time_special(seed, rng, param):
    """One stamp, or every stamp from some row on, set to a huge or special value.

    ``param`` is ``VALUE@WHERE`` (either part may be empty), WHERE one of
    ``one``, ``last``, ``tail``, ``first``.
    """
    t = _Text(seed)
    value, _, where = param.partition("@")
    value = _pick(rng, SPECIAL_STAMPS, value)
    where = _pick(rng, ("one", "last", "tail", "first"), where)
    n = len(t.data)
    rows = {
        "one": [t.data[int(rng.integers(n))]],
        "last": [t.data[-1]],
        "first": [t.data[0]],
        "tail": t.data[int(rng.integers(n)) :],
    }[where]
    for i in rows:
        _set_stamp(t, i, value)
    return {seed.main: t.bytes()}


def _t_time_restart(seed, rng, param):
    """Two copies of the data: the time restarts (runs concatenated with ``cat``)."""
    t = _Text(seed)
    rows = [t.lines[i] for i in t.data]
    if not rows[-1].endswith("\n"):
        rows[-1] += "\n"
    t.lines += rows
    return {seed.main: t.bytes()}


def _t_bom(seed, rng, param):
    return {seed.main: b"\xef\xbb\xbf" + seed.files[seed.main]}


def _t_crlf(seed, rng, param):
    data = seed.files[seed.main]
    mode = _pick(rng, ("crlf", "cr", "mixed"), param)
    if mode == "crlf":
        return {seed.main: data.replace(b"\n", b"\r\n")}
    if mode == "cr":
        return {seed.main: data.replace(b"\n", b"\r")}
    lines = data.splitlines(keepends=True)
    return {
        seed.main: b"".join(
            x.replace(b"\n", b"\r\n") if k % 2 else x for k, x in enumerate(lines)
        )
    }


def _t_latin1(seed, rng, param):
    """Latin-1 bytes ("Pålsjö") in the first header line, or a Latin-1 operator line."""
    t = _Text(seed)
    mode = _pick(rng, ("first", "operator", "utf8"), param)
    mark = "%" if t.fmt == "exc" else "#"
    if mode == "first":
        t.lines[0] = t.lines[0].rstrip("\r\n") + " (Pålsjö, Lund)\n"
        return {seed.main: t.bytes()}
    if mode == "operator":
        sep = ": " if t.fmt == "exc" else " "
        t.lines.insert(1, f"{mark} operator{sep}Anders Pålsjö\n")
        return {seed.main: t.bytes()}
    data = seed.files[seed.main]
    first, rest = data.split(b"\n", 1)
    return {seed.main: first + " — Pålsjö".encode() + b"\n" + rest}


def _t_huge_line(seed, rng, param):
    """A data line of about SIZE bytes (default 1-2 MB) in the middle.

    ``param`` is ``SIZE@FILLER``, FILLER one of ``digits`` (one long number),
    ``fields`` (many fields), ``spaces``, ``header`` (a huge metadata line) and
    ``signal`` (a Palsjo signal declaration with a huge field list).
    """
    t = _Text(seed)
    size, _, filler = param.partition("@")
    size = int(size) if size else int(rng.integers(1, 3)) * 1_000_000
    filler = _pick(rng, ("digits", "fields", "spaces", "header", "signal"), filler)
    if filler in ("header", "signal"):
        mark = "%" if t.fmt == "exc" else "#"
        text = "operator: " + "x" * size if t.fmt == "exc" else "operator " + "x" * size
        if filler == "signal" and t.fmt == "plog":
            text = "signal force period=0.001 unit=N,Ndm fields=" + ",f" * (size // 2)
        t.lines.insert(1, f"{mark} {text}\n" if t.fmt == "exc" else f"{mark}{text}\n")
        return {seed.main: t.bytes()}
    if filler == "digits":
        line = "0." + "1" * size
    elif filler == "fields":
        line = " ".join(["1.0"] * (size // 4))
    else:
        line = "0.1" + " " * size + "2"
    i = t.data[len(t.data) // 2]
    t.lines.insert(i, line + "\n")
    return {seed.main: t.bytes()}


def _t_frozen(seed, rng, param):
    """A frozen sensor: every wrench value equal to the first row's (``param`` "first")
    or all zero ("zero")."""
    t = _Text(seed)
    zero = _pick(rng, ("first", "first", "zero"), param) == "zero"
    first = None
    for i in t.data:
        cols = t.value_cols(i, "w")
        if not cols:
            continue
        toks = t.tokens(i)
        if first is None:
            first = ["0.0"] * len(cols) if zero else [toks[c] for c in cols]
        for c, v in zip(cols, first, strict=False):
            toks[c] = v
        t.set_tokens(i, toks)
    return {seed.main: t.bytes()}


def _t_frozen_joints(seed, rng, param):
    """Joints that do not move (while the reference, if logged, does)."""
    t = _Text(seed)
    first = None
    for i in t.data:
        cols = t.value_cols(i, "q")
        if not cols:
            continue
        toks = t.tokens(i)
        if first is None:
            first = [toks[c] for c in cols]
        for c, v in zip(cols, first, strict=False):
            toks[c] = v
        t.set_tokens(i, toks)
    return {seed.main: t.bytes()}


def _t_blank_comments(seed, rng, param):
    """Blank lines, trailing blanks and comment lines between data lines (all valid)."""
    t = _Text(seed)
    mark = "%" if t.fmt == "exc" else "#"
    for i in sorted(rng.choice(t.data, 5, replace=False).tolist(), reverse=True):
        t.lines.insert(
            i, _pick(rng, ("\n", "   \n", f"{mark} a comment\n", "\t\n"), "")
        )
    return {seed.main: t.bytes()}


def _empty(seed, rng, param):
    return {**seed.files, seed.main if seed.kind != "bag" else "bag_0.mcap": b""}


def _t_header_only(seed, rng, param):
    t = _Text(seed)
    return {seed.main: "".join(t.lines[i] for i in t.head).encode("latin-1")}


def _random_bytes(seed, rng, param):
    n = int(rng.integers(1, 4096))
    body = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    prefix = (
        _pick(
            rng,
            (
                b"",
                b"% Exc_handler log\n",
                b"#PALSJO 1\n",
                b"\x89MCAP0\r\n",
                b"MATLAB 5.0 MAT-file",
            ),
            "",
        )
        if not param
        else b""
    )
    name = seed.main if seed.kind != "bag" else "bag_0.mcap"
    return {**seed.files, name: prefix + body}


def _p_header(seed, rng, param):
    """A broken Palsjo header: bad periods, fields, units, signals.

    ``param`` is ``VARIANT@SIGNAL`` (either part may be empty), e.g.
    ``period=1e300@force``.
    """
    t = _Text(seed)
    variants = (
        "period=1e300",
        "period=0",
        "period=-0.005",
        "period=nan",
        "period=abc",
        "period=1e-300",
        "fields5",
        "fields_dup",
        "unit=furlong",
        "joint_deg",
        "no_force",
        "no_joints",
        "no_palsjo",
        "redeclare",
        "no_fields",
    )
    v, _, which = param.partition("@")
    v = _pick(rng, variants, v)
    sig = {s.split()[1]: i for i, s in enumerate(t.lines) if s.startswith("#signal")}
    which = which or ("force" if rng.random() < 0.5 else "joints")
    i = sig[which]
    line = t.lines[i]
    if v.startswith("period="):
        t.lines[i] = (
            " ".join(
                ("period=" + v.split("=", 1)[1]) if p.startswith("period=") else p
                for p in line.split()
            )
            + "\n"
        )
    elif v == "fields5":
        t.lines[i] = line.replace(",mz", "").replace(",j6", "")
    elif v == "fields_dup":
        t.lines[i] = line.replace("fy", "fx").replace("j2", "j1")
    elif v == "unit=furlong":
        t.lines[i] = (
            " ".join(
                "unit=furlong" if p.startswith("unit=") else p for p in line.split()
            )
            + "\n"
        )
    elif v == "joint_deg":
        t.lines[sig["joints"]] = t.lines[sig["joints"]].replace(
            "unit=motor_rad", "unit=joint_deg"
        )
    elif v in ("no_force", "no_joints"):
        del t.lines[sig[v[3:]]]
    elif v == "no_palsjo":
        t.lines = [s for s in t.lines if not s.startswith("#PALSJO")]
    elif v == "redeclare":
        t.lines.insert(i + 1, line.replace("period=", "period=9"))
    elif v == "no_fields":
        t.lines[i] = (
            " ".join(p for p in line.split() if not p.startswith("fields=")) + "\n"
        )
    return {seed.main: t.bytes()}


# ---------------------------------------------------------------------------
# MAT-files


def _mat_load(seed: Seed) -> dict:
    import scipy.io

    v = scipy.io.loadmat(io.BytesIO(seed.files[seed.main]))
    return {k: x for k, x in v.items() if not k.startswith("__")}


def _mat_save(seed: Seed, variables: dict) -> Files:
    """MAT-file v5 bytes with a fixed header text (deterministic)."""
    import scipy.io

    buf = io.BytesIO()
    scipy.io.savemat(buf, variables, format="5", do_compression=False, oned_as="column")
    data = bytearray(buf.getvalue())
    data[:116] = b"MATLAB 5.0 MAT-file, surfid fuzz suite".ljust(116, b" ")
    return {seed.main: bytes(data)}


def _m_drop(seed, rng, param):
    v = _mat_load(seed)
    del v[_pick(rng, ("t", "q", "f", "m"), param)]
    return _mat_save(seed, v)


def _m_shape(seed, rng, param):
    v = _mat_load(seed)
    kind = _pick(
        rng, ("q5", "qT", "t2", "f4", "short", "empty", "scalar_t", "3d"), param
    )
    if kind == "q5":
        v["q"] = v["q"][:, :5]
    elif kind == "qT":
        v["q"] = v["q"].T
    elif kind == "t2":
        v["t"] = np.column_stack([v["t"], v["t"]])
    elif kind == "f4":
        v["f"] = np.column_stack([v["f"], v["f"][:, :1]])
    elif kind == "short":
        name = _pick(rng, ("t", "q", "f", "m"), "")
        v[name] = v[name][:-3]
    elif kind == "empty":
        for k in ("t", "q", "f", "m"):
            v[k] = v[k][:0]
    elif kind == "scalar_t":
        v["t"] = np.array([[0.0]])
    else:
        v["q"] = v["q"].reshape(-1, 6, 1).repeat(2, axis=2)
    return _mat_save(seed, v)


def _m_type(seed, rng, param):
    v = _mat_load(seed)
    kind = _pick(
        rng,
        (
            "string",
            "complex",
            "int8",
            "bool",
            "struct",
            "cell",
            "robot_num",
            "h_text",
            "h_neg",
            "h_huge",
            "h_nan",
        ),
        param,
    )
    name = _pick(rng, ("t", "q", "f", "m"), "")
    if kind == "string":
        v[name] = "not numbers"
    elif kind == "complex":
        v[name] = v[name] + 1j
    elif kind == "int8":
        v[name] = v[name].astype(np.int8)
    elif kind == "bool":
        v[name] = v[name] > 0
    elif kind == "struct":
        v[name] = {"a": v[name]}
    elif kind == "cell":
        cell = np.empty((1, 2), dtype=object)
        cell[0, 0], cell[0, 1] = v[name], "x"
        v[name] = cell
    elif kind == "robot_num":
        v["robot"] = np.array([[7.0]])
    elif kind == "h_text":
        v["h"] = "five ms"
    elif kind == "h_neg":
        v["h"] = np.array([[-0.005]])
    elif kind == "h_huge":
        v["h"] = np.array([[1e300]])
    else:
        v["h"] = np.array([[np.nan]])
    return _mat_save(seed, v)


def _m_values(seed, rng, param):
    """Special values in q, f or m: a few cells or a whole column.

    ``param`` is ``VALUE@VARIABLE@WHERE`` (any part may be empty), WHERE
    ``cells`` or ``column``, e.g. ``nan@q@cells``.
    """
    v = _mat_load(seed)
    value, name, where = [*param.split("@"), "", ""][:3]
    value = float(_pick(rng, ("nan", "inf", "-inf", "1e308", "-1e308", "1e30"), value))
    name = _pick(rng, ("q", "f", "m"), name)
    a = np.array(v[name], dtype=float)
    j = int(rng.integers(a.shape[1]))
    if _pick(rng, ("column", "cells", "cells"), where) == "column":
        a[:, j] = value
    else:
        a[rng.integers(0, a.shape[0], int(rng.integers(1, 6))), j] = value
    v[name] = a
    return _mat_save(seed, v)


def _m_force_column(seed, rng, param):
    """A whole force column at ``param`` (default -1e308): the issue's bias error."""
    v = _mat_load(seed)
    f = np.array(v["f"], dtype=float)
    f[:, int(rng.integers(3))] = float(param or "-1e308")
    v["f"] = f
    return _mat_save(seed, v)


def _m_time(seed, rng, param):
    v = _mat_load(seed)
    t = np.array(v["t"], dtype=float)
    kind = _pick(
        rng,
        ("reverse", "offset", "huge", "1e300", "dup", "nan", "restart", "all_equal"),
        param,
    )
    if kind == "reverse":
        t = t[::-1]
    elif kind == "offset":
        t = t + 1e12
    elif kind == "huge":
        t[int(rng.integers(len(t))) :] = 1.8e308
    elif kind == "1e300":
        t[int(rng.integers(len(t)))] = 1e300
    elif kind == "dup":
        k = int(rng.integers(1, len(t)))
        t[k] = t[k - 1]
    elif kind == "nan":
        t[rng.integers(0, len(t), 3)] = np.nan
    elif kind == "restart":
        t[len(t) // 2 :] -= t[len(t) // 2] - t[0]
    else:
        t[:] = t[0]
    v["t"] = t
    return _mat_save(seed, v)


def _m_frozen(seed, rng, param):
    v = _mat_load(seed)
    for k in ("f", "m"):
        a = np.array(v[k], dtype=float)
        v[k] = np.repeat(a[:1], len(a), axis=0)
    return _mat_save(seed, v)


def _m_header(seed, rng, param):
    data = bytearray(seed.files[seed.main])
    kind = _pick(rng, ("v73", "v4", "endian", "version"), param)
    if kind == "v73":
        data[:116] = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, HDF5 schema 1.00".ljust(
            116
        )
    elif kind == "v4":
        data[:128] = bytes(128)
    elif kind == "endian":
        data[126:128] = b"MI"
    else:
        data[124:126] = b"\x00\x02"
    return {seed.main: bytes(data)}


# ---------------------------------------------------------------------------
# MCAP (session files, ROS 2 bags)

MCAP_MAGIC = b"\x89MCAP0\r\n"
OP_CHUNK, OP_DATA_END, OP_FOOTER = 0x06, 0x0F, 0x02


def mcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of each top-level record of an MCAP file, to the footer."""
    out = []
    pos = len(MCAP_MAGIC)
    while pos + 9 <= len(data):
        op = data[pos]
        end = pos + 9 + int.from_bytes(data[pos + 1 : pos + 9], "little")
        out.append((op, pos, end))
        pos = end
        if op == OP_FOOTER:
            break
    return out


def _mcap_file(seed: Seed) -> str:
    return "bag_0.mcap" if seed.kind == "bag" else seed.main


def _with(seed: Seed, data: bytes) -> Files:
    return {**seed.files, _mcap_file(seed): data}


def _x_truncate_frac(seed, rng, param):
    """Cut at 10/50/90/99 % (a recorder killed mid-write)."""
    data = seed.files[_mcap_file(seed)]
    frac = float(_pick(rng, ("0.1", "0.5", "0.9", "0.99", "0.999"), param))
    return _with(seed, data[: int(len(data) * frac)])


def _x_truncate_record(seed, rng, param):
    """Cut inside a record (a chunk, usually): mid-record truncation."""
    data = seed.files[_mcap_file(seed)]
    recs = mcap_records(data)
    chunks = [r for r in recs if r[0] == OP_CHUNK]
    pool = chunks if (param == "chunk" or (not param and rng.random() < 0.7)) else recs
    _, a, b = pool[int(rng.integers(len(pool)))]
    return _with(seed, data[: int(rng.integers(a + 1, b))])


def _x_no_summary(seed, rng, param):
    """No summary section: cut before or after the DataEnd record, or at the footer."""
    data = seed.files[_mcap_file(seed)]
    recs = mcap_records(data)
    end = next(r for r in recs if r[0] == OP_DATA_END)
    foot = next(r for r in recs if r[0] == OP_FOOTER)
    where = _pick(
        rng, ("before_data_end", "after_data_end", "no_footer", "no_magic"), param
    )
    cut = {
        "before_data_end": end[1],
        "after_data_end": end[2],
        "no_footer": foot[1],
        "no_magic": foot[2],
    }[where]
    return _with(seed, data[:cut])


def _x_drop_chunk(seed, rng, param):
    """A chunk spliced out (the summary's offsets now point elsewhere)."""
    data = seed.files[_mcap_file(seed)]
    chunks = [r for r in mcap_records(data) if r[0] == OP_CHUNK]
    _, a, b = chunks[int(rng.integers(len(chunks)))]
    return _with(seed, data[:a] + data[b:])


def _x_flip_chunk(seed, rng, param):
    """Bytes flipped inside one chunk (CRC or decompression errors)."""
    data = bytearray(seed.files[_mcap_file(seed)])
    recs = mcap_records(bytes(data))
    chunks = [r for r in recs if r[0] == OP_CHUNK]
    region = _pick(rng, ("chunk", "summary", "any"), param)
    if region == "chunk":
        _, a, b = chunks[int(rng.integers(len(chunks)))]
    elif region == "summary":
        a = next(r for r in recs if r[0] == OP_DATA_END)[2]
        b = len(data)
    else:
        a, b = 0, len(data)
    for _ in range(int(rng.integers(1, 6))):
        pos = int(rng.integers(a, b))
        data[pos] ^= int(rng.integers(1, 256))
    return _with(seed, bytes(data))


def _x_length(seed, rng, param):
    """A record length field set to a huge value."""
    data = bytearray(seed.files[_mcap_file(seed)])
    recs = mcap_records(bytes(data))
    _, a, _b = recs[int(rng.integers(len(recs)))]
    value = int(_pick(rng, (str(2**63), str(2**64 - 1), str(2**40), "0"), param))
    data[a + 1 : a + 9] = value.to_bytes(8, "little")
    return _with(seed, bytes(data))


def _ros2_rebuild(seed, t, q, w, frame="sensor") -> Files:
    bag = ros2_bag_bytes(t, q, w, frame=frame)
    if seed.kind == "bag":
        return {"metadata.yaml": bag_metadata(len(t), 4.5), "bag_0.mcap": bag}
    return {seed.main: bag}


def _r_semantic(seed, rng, param):
    """A ROS 2 bag with bad content: special values, stamps, frames, a frozen sensor."""
    t, q, w = (a.copy() for a in seed_arrays(seed.name))
    kind = _pick(
        rng,
        (
            "nan_w",
            "inf_q",
            "huge_w",
            "reverse",
            "dup",
            "offset",
            "frozen",
            "frame",
            "zero_stamps",
            "few",
        ),
        param,
    )
    frame = "sensor"
    n = len(t)
    if kind == "nan_w":
        w[rng.integers(0, n, 5), int(rng.integers(6))] = np.nan
    elif kind == "inf_q":
        q[rng.integers(0, n, 5), int(rng.integers(6))] = np.inf
    elif kind == "huge_w":
        w[:, int(rng.integers(6))] = 1e308
    elif kind == "reverse":
        t = t[::-1].copy()
    elif kind == "dup":
        k = int(rng.integers(1, n))
        t[k] = t[k - 1]
    elif kind == "offset":
        t = t + 2.0e9 - 1.7e9
    elif kind == "frozen":
        w[:] = w[0]
    elif kind == "frame":
        frame = _pick(rng, ("world", "", "/tool0", "base_link", "tcp"), "")
    elif kind == "zero_stamps":
        t = t * 0.0 - BAG_T0_OFFSET_S
    else:
        t, q, w = t[:2], q[:2], w[:2]
    return _ros2_rebuild(seed, t, q, w, frame)


BAG_T0_OFFSET_S = 1_700_000_000.0


def _b_metadata(seed, rng, param):
    files = dict(seed.files)
    kind = _pick(
        rng,
        (
            "missing",
            "sqlite3",
            "missing_file",
            "garbage",
            "empty",
            "extra_file",
            "no_list",
        ),
        param,
    )
    meta = files["metadata.yaml"].decode()
    if kind == "missing":
        del files["metadata.yaml"]
    elif kind == "sqlite3":
        files["metadata.yaml"] = meta.replace(
            "storage_identifier: mcap", "storage_identifier: sqlite3"
        ).encode()
    elif kind == "missing_file":
        files["metadata.yaml"] = meta.replace("bag_0.mcap", "bag_1.mcap").encode()
    elif kind == "garbage":
        files["metadata.yaml"] = rng.integers(0, 256, 300, dtype=np.uint8).tobytes()
    elif kind == "empty":
        files["metadata.yaml"] = b""
    elif kind == "extra_file":
        files["metadata.yaml"] = meta.replace(
            "    - bag_0.mcap\n", "    - bag_0.mcap\n    - ../../etc/passwd\n"
        ).encode()
    else:
        files["metadata.yaml"] = meta.replace(
            "  relative_file_paths:\n    - bag_0.mcap\n", ""
        ).encode()
    return files


# ---------------------------------------------------------------------------
# the registry

TEXT, MAT, MCAP, BAG = (frozenset({k}) for k in ("text", "mat", "mcap", "bag"))
ANY = frozenset({"text", "mat", "mcap", "bag"})
FILES = frozenset({"text", "mat", "mcap"})
EXC = frozenset({"exc", "exc31", "sweep"})
PLOG = frozenset({"plog"})
ROS = frozenset({"ros2", "bag"})


def _flip_any(seed, rng, param):
    return _byte_flip(
        seed, rng, param, target=_mcap_file(seed) if seed.kind == "bag" else seed.main
    )


def _truncate_any(seed, rng, param):
    name = _mcap_file(seed) if seed.kind == "bag" else seed.main
    data = seed.files[name]
    cut = int(param) if param else int(rng.integers(0, len(data)))
    return {**seed.files, name: data[:cut]}


def _m(name, cls, kinds, fn, **kw) -> Mutation:
    return Mutation(name=name, cls=cls, kinds=kinds, fn=fn, **kw)


MUTATIONS: dict[str, Mutation] = {
    m.name: m
    for m in (
        _m("none", "valid", ANY, lambda s, r, p: dict(s.files)),
        _m("truncate", "truncation", ANY, _truncate_any),
        _m("truncate_line", "truncation", TEXT, _t_truncate_line),
        _m("byte_flip", "bytes", ANY, _flip_any),
        _m("byte_flip_header", "bytes", FILES, _t_byte_flip_header),
        _m("empty", "bytes", ANY, _empty),
        _m("random_bytes", "bytes", ANY, _random_bytes),
        _m("line_shuffle", "lines", TEXT, _t_shuffle),
        _m("line_duplicate", "lines", TEXT, _t_duplicate),
        _m("line_delete", "lines", TEXT, _t_delete),
        _m("blank_comment_lines", "lines", TEXT, _t_blank_comments),
        _m("header_only", "lines", TEXT, _t_header_only),
        _m("column_add", "columns", TEXT, _t_column_add),
        _m("column_remove", "columns", TEXT, _t_column_remove),
        _m("numbers", "numbers", TEXT, _t_numbers),
        _m("column_value", "numbers", TEXT, _t_column_value),
        _m("force_value", "numbers", TEXT, _t_force_value),
        _m("time_reverse", "time", TEXT, _t_time_reverse),
        _m("time_offset", "time", TEXT, _t_time_offset),
        _m("time_special", "time", TEXT, _t_time_special),
        _m("time_restart", "time", TEXT, _t_time_restart),
        _m("bom", "encoding", TEXT, _t_bom),
        _m("crlf", "encoding", TEXT, _t_crlf),
        _m("latin1_header", "encoding", TEXT, _t_latin1),
        _m("huge_line", "huge", TEXT, _t_huge_line),
        _m("frozen_wrench", "sensor", TEXT, _t_frozen),
        _m("frozen_joints", "sensor", TEXT, _t_frozen_joints, seeds=EXC),
        _m("plog_header", "plog", TEXT, _p_header, seeds=PLOG),
        _m("mat_drop_var", "mat", MAT, _m_drop),
        _m("mat_shape", "mat", MAT, _m_shape),
        _m("mat_type", "mat", MAT, _m_type),
        _m("mat_values", "numbers", MAT, _m_values),
        _m("mat_force_column", "numbers", MAT, _m_force_column),
        _m("mat_time", "time", MAT, _m_time),
        _m("mat_frozen", "sensor", MAT, _m_frozen),
        _m("mat_header", "mat", MAT, _m_header),
        _m("mcap_truncate_frac", "mcap", MCAP | BAG, _x_truncate_frac),
        _m("mcap_truncate_record", "mcap", MCAP | BAG, _x_truncate_record),
        _m("mcap_no_summary", "mcap", MCAP | BAG, _x_no_summary),
        _m("mcap_drop_chunk", "mcap", MCAP | BAG, _x_drop_chunk),
        _m("mcap_flip", "mcap", MCAP | BAG, _x_flip_chunk),
        _m("mcap_length", "mcap", MCAP | BAG, _x_length),
        _m("ros2_content", "ros2", MCAP | BAG, _r_semantic, seeds=ROS),
        _m("bag_metadata", "ros2", BAG, _b_metadata),
    )
}
"""Every byte-level mutator, by name."""

OUTPUT_COMMANDS = frozenset({"ingest", "fit", "calibrate", "batch"})

LAYOUTS: dict[str, Mutation] = {
    m.name: m
    for m in (
        Mutation(name="fifo_input", cls="special", kinds=ANY),
        Mutation(
            name="out_is_input",
            cls="special",
            kinds=ANY,
            commands=frozenset({"ingest", "calibrate", "fit", "batch"}),
        ),
        Mutation(
            name="out_contains_input",
            cls="special",
            kinds=ANY,
            commands=frozenset({"ingest", "fit", "batch"}),
        ),
        Mutation(
            name="out_below_input",
            cls="special",
            kinds=FILES,
            commands=frozenset({"ingest", "fit", "calibrate"}),
        ),
        Mutation(
            name="out_below_file", cls="special", kinds=ANY, commands=OUTPUT_COMMANDS
        ),
        Mutation(
            name="out_long_name",
            cls="special",
            kinds=ANY,
            commands=frozenset({"ingest", "fit", "calibrate"}),
        ),
        Mutation(
            name="out_immutable", cls="special", kinds=ANY, commands=OUTPUT_COMMANDS
        ),
        Mutation(
            name="out_exists",
            cls="special",
            kinds=ANY,
            commands=frozenset({"ingest", "fit", "calibrate"}),
        ),
    )
}
"""Special files and output paths: built by :func:`tests.fuzz.contract.prepare`."""

ALL: dict[str, Mutation] = {**MUTATIONS, **LAYOUTS}


def mutate(seed: Seed, name: str, rng_seed: int, param: str = "") -> Files:
    """The files of ``seed`` with mutation ``name`` (layouts: the seed's files)."""
    m = ALL[name]
    if m.fn is None:
        return dict(seed.files)
    return m.fn(seed, np.random.default_rng(rng_seed), param)


__all__ = ["ALL", "LAYOUTS", "MUTATIONS", "Mutation", "mcap_records", "mutate"]
