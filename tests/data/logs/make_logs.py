"""Regenerate the small lab logs in this directory (valid and broken ones).

Run ``python tests/data/logs/make_logs.py`` from the repository root. The
files are written with plain string formatting (and ``scipy.io.savemat`` for
the MAT-files), not with surfid's writers, so the readers are tested against
the lab's format description (``lab-logs.md``) rather than against
themselves. Each broken file has exactly one defect of the table in
``lab-logs.md``; ``tests/io/conftest.py`` documents where.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent

# Thesis start pose q = (0, 0, 0, 90°, 90°, 0) in motor radians (lab-logs.md).
START_MOTORS = [0.0, 0.0, 0.0, 141.3717, 125.6637, -125.6637]

HEADER = [
    "% Exc_handler log",
    "% robot: irb2000",
    "% h: 0.005",
    "% started: 2000-10-03T10:15:00",
    "% trajectory: circle150",
    "% operator: lund",
]
COLUMNS = (
    "t qr1 qr2 qr3 qr4 qr5 qr6 q1 q2 q3 q4 q5 q6 tau1 tau2 tau3 tau4 tau5 tau6 "
    "qd1 qd2 qd3 qd4 qd5 qd6 fx fy fz mx my mz"
)


def exc_row(k: int, t: float | None = None) -> list[str]:
    """The k-th sample of a slow motion of joint 1 with a -4 N contact."""
    t = 0.005 * k if t is None else t
    m = list(START_MOTORS)
    m[0] = 0.012 * k  # motor 1 turns slowly
    qr = [x + (0.001 if i == 0 else 0.0) for i, x in enumerate(m)]
    tau = [0.1 * (i + 1) + 0.001 * k for i in range(6)]
    qd = [2.4 if i == 0 else 0.0 for i in range(6)]
    wrench = [0.1, -0.2, -4.0 + 0.01 * k, 0.01, 0.02, -0.005]
    return [f"{t:.3f}"] + [f"{x:.4f}" for x in qr + m + tau + qd + wrench]


def exc_lines(n: int, start: int = 0) -> list[str]:
    return [" ".join(exc_row(k)) for k in range(start, start + n)]


def write_text(
    name: str, lines: list[str], end: str = "\n", final: bool = True
) -> None:
    text = end.join(lines) + (end if final else "")
    (HERE / name).write_bytes(text.encode("utf-8"))


def make_exc() -> None:
    full = [*HEADER, "% columns: " + COLUMNS]
    data = exc_lines(20)
    write_text("exc/valid.txt", full + data)
    write_text("exc/default_columns.txt", HEADER + data)
    crlf = [
        *full[:3],
        "",
        *full[3:],
        *[x + "  " for x in data[:10]],
        "",
        "   ",
        *data[10:],
    ]
    write_text("exc/crlf_blank.txt", crlf, end="\r\n")
    # reordered columns, optional groups left out, one extra column
    names = "q1 q2 q3 q4 q5 q6 t temp fx fy fz mx my mz".split()
    rows = []
    for k in range(5):
        r = exc_row(k)
        rows.append(" ".join([*r[7:13], r[0], "21.5", *r[25:31]]))
    write_text("exc/reordered_extra.txt", ["% columns: " + " ".join(names), *rows])
    write_text(
        "exc/missing_column.txt",
        [
            "% columns: " + COLUMNS.replace(" fz", ""),
            *[" ".join(exc_row(k)[:27] + exc_row(k)[28:]) for k in range(3)],
        ],
    )
    cut = [*data[:19], data[19][:40]]
    write_text("exc/truncated_last.txt", full + cut, final=False)
    bad = list(data)
    bad[9] = " ".join(bad[9].split()[:29])  # line 17: 29 fields
    write_text("exc/bad_fields.txt", full + bad)
    num = list(data)
    num[9] = num[9].replace(num[9].split()[5], "1.2.3", 1)  # line 17
    write_text("exc/bad_number.txt", full + num)
    nan = [r.split() for r in data]
    nan[4][25] = "NaN"  # fx, line 12
    nan[7][8] = "Inf"  # q2, line 15
    nan[8][26] = "-inf"  # fy, line 16
    write_text("exc/nan_inf.txt", full + [" ".join(r) for r in nan])
    nm = [r.split() for r in data]
    nm[9][0] = "0.040"  # line 17: after 0.040 at line 16 -> duplicate
    write_text("exc/duplicate_time.txt", full + [" ".join(r) for r in nm])
    nm = [r.split() for r in data]
    nm[9][0] = "0.030"  # line 17: before 0.040 at line 16
    write_text("exc/non_monotonic.txt", full + [" ".join(r) for r in nm])
    gaps = data[:8] + data[11:15] + data[16:]  # lost samples 8-10 and 15
    write_text("exc/gaps.txt", full + gaps)
    write_text("exc/empty.txt", [], final=False)
    write_text("exc/header_only.txt", full)
    rng = np.random.default_rng(2000)
    (HERE / "exc/garbage.txt").write_bytes(
        rng.integers(0, 256, 700, dtype=np.uint8).tobytes()
    )
    # two logs concatenated with `cat`: the second header is in the middle
    write_text("exc/two_runs.txt", full + exc_lines(10) + full + exc_lines(10))


MAT_HEADER = (
    b"MATLAB 5.0 MAT-file, Platform: GLNXA64, Created on: Tue Oct  3 10:15:00 2000"
)


def _savemat(name: str, variables: dict) -> None:
    import scipy.io

    buf = io.BytesIO()
    scipy.io.savemat(buf, variables, do_compression=True, oned_as="column")
    data = bytearray(buf.getvalue())
    data[:116] = MAT_HEADER.ljust(116, b" ")
    (HERE / name).write_bytes(bytes(data))


def mat_vars(n: int = 20) -> dict:
    rows = np.array([[float(x) for x in exc_row(k)] for k in range(n)])
    return {
        "t": rows[:, :1],
        "qr": rows[:, 1:7],
        "q": rows[:, 7:13],
        "tau": rows[:, 13:19],
        "qd": rows[:, 19:25],
        "f": rows[:, 25:28],
        "m": rows[:, 28:31],
        "h": 0.005,
        "robot": "irb2000",
    }


def make_mat() -> None:
    v = mat_vars()
    _savemat("mat/valid.mat", v)
    _savemat("mat/minimal.mat", {k: v[k] for k in ("t", "q", "f", "m")})
    _savemat("mat/missing_q.mat", {k: x for k, x in v.items() if k != "q"})
    _savemat("mat/bad_shape.mat", {**v, "q": v["q"][:, :5]})
    nan = {**v, "f": v["f"].copy()}
    nan["f"][3, 2] = math.nan
    _savemat("mat/nan.mat", nan)
    nm = {**v, "t": v["t"].copy()}
    nm["t"][9, 0] = nm["t"][8, 0]
    _savemat("mat/duplicate_time.mat", nm)
    two = {
        k: (np.concatenate([x[:10], x[:10]]) if isinstance(x, np.ndarray) else x)
        for k, x in v.items()
    }
    _savemat("mat/two_runs.mat", two)
    valid = (HERE / "mat/valid.mat").read_bytes()
    (HERE / "mat/truncated.mat").write_bytes(valid[: len(valid) // 2])
    (HERE / "mat/not_mat.mat").write_bytes(b"% Exc_handler log\n0.0 1 2 3\n")


PLOG_HEADER = [
    "#PALSJO 1",
    "#robot irb2000",
    "#start 2000-10-03T10:15:00",
    "#signal joints period=0.005 unit=motor_rad fields=j1,j2,j3,j4,j5,j6",
    "#signal force period=0.001 unit=N,Ndm fields=fx,fy,fz,mx,my,mz",
]


def joint_line(k: int, t: float | None = None, unit: str = "motor_rad") -> str:
    t = 0.005 * k if t is None else t
    m = list(START_MOTORS)
    m[0] = 0.012 * k
    if unit == "joint_deg":
        vals = [0.012 * k / 120 * 180 / math.pi, 0, 0, 90, 90, 0]
    else:
        vals = m
    return f"joints {t:.6f} " + " ".join(f"{x:.4f}" for x in vals)


def force_value(j: int) -> list[float]:
    """Raw force sample j (1 kHz): -4 N contact plus a 5 Hz ripple and 300 Hz noise."""
    t = 0.001 * j
    fz = (
        -4.0
        + 0.2 * math.sin(2 * math.pi * 5 * t)
        + 0.3 * math.sin(2 * math.pi * 300 * t)
    )
    return [0.1, -0.2, fz, 0.01, 0.02, -0.005]


def force_line(j: int, t: float | None = None) -> str:
    t = 0.001 * j if t is None else t
    return f"force {t:.6f} " + " ".join(f"{x:.4f}" for x in force_value(j))


def plog_lines(
    n_joints: int = 41, joint_unit: str = "motor_rad", skip_joints: tuple[int, ...] = ()
) -> list[str]:
    """0.2 s: joints at 200 Hz and forces at 1 kHz, in time order (joints first)."""
    out = []
    for j in range(5 * (n_joints - 1) + 1):
        if j % 5 == 0 and j // 5 not in skip_joints:
            out.append(joint_line(j // 5, unit=joint_unit))
        out.append(force_line(j))
    return out


def make_plog() -> None:
    data = plog_lines()
    write_text("plog/valid.plog", PLOG_HEADER + data)
    hdr = [
        *PLOG_HEADER[:3],
        PLOG_HEADER[3].replace("motor_rad", "joint_deg"),
        PLOG_HEADER[4].replace("N,Ndm", "N,Nm"),
    ]
    write_text("plog/joint_deg.plog", hdr + plog_lines(joint_unit="joint_deg"))
    extra = [*PLOG_HEADER, "#signal temp period=0.1 unit=degC fields=temp"]
    write_text(
        "plog/extra_signal.plog", extra + data[:3] + ["temp 0.000000 21.5"] + data[3:]
    )
    write_text(
        "plog/truncated_last.plog",
        PLOG_HEADER + data[:-1] + [data[-1][:20]],
        final=False,
    )
    bad = list(data)
    bad[50] = " ".join(bad[50].split()[:5])  # line 56
    write_text("plog/bad_fields.plog", PLOG_HEADER + bad)
    unk = list(data)
    unk.insert(50, "torque 0.040000 1 2 3 4 5 6")  # line 56
    write_text("plog/unknown_signal.plog", PLOG_HEADER + unk)
    nm = list(data)
    i = nm.index(joint_line(10))
    nm[i] = joint_line(10, t=0.030)  # joints t goes back from 0.045 to 0.030
    write_text("plog/non_monotonic.plog", PLOG_HEADER + nm)
    run = plog_lines(n_joints=21)
    write_text("plog/two_runs.plog", PLOG_HEADER + run + run)
    write_text(
        "plog/missing_force.plog",
        PLOG_HEADER[:4] + [x for x in data if x.startswith("joints")],
    )
    nan = list(data)
    i = nan.index(force_line(100))
    nan[i] = force_line(100).rsplit(" ", 4)[0] + " NaN 0.0100 0.0200 -0.0050"
    write_text("plog/nan.plog", PLOG_HEADER + nan)
    write_text("plog/gaps.plog", PLOG_HEADER + plog_lines(skip_joints=(10, 11, 12)))
    write_text("plog/header_only.plog", PLOG_HEADER)


def main() -> None:
    for sub in ("exc", "mat", "plog"):
        (HERE / sub).mkdir(exist_ok=True)
    make_exc()
    make_mat()
    make_plog()


if __name__ == "__main__":
    main()
