"""The results CSV: every float written as the shortest text that reads back to it, bit for bit."""
from __future__ import annotations

import numpy as np
import pytest

from master.results.csv_file import format_rows, read_csv
from master.results.files import CsvSink, write_csv

TRICKY = np.array([
    0.0, -0.0,  # zero and negative zero ("0", "-0")
    5e-324, -5e-324, 2.225073858507201e-308,  # subnormals
    2.2250738585072014e-308, 1.7976931348623157e308, -1.7976931348623157e308,  # smallest normal, largest
    1e300, -1e300, 1e-300,  # one significant digit, where %.17g writes 1.0000000000000001e+300
    0.1, 1 / 3, 2 / 3, 0.30000000000000004, np.pi, 9.999999999999999e22, 5e-7,  # 1 to 17 digits
    1.0, -1.0, 2.0, 1e16, 2.0 ** 53, 2.0 ** 53 + 2, 1e17, 123456789012345678.0,  # integers as floats
    1e-5, 1e-4, 1e15, 1e-310,  # where %g switches to and from exponents
    np.nan, np.inf, -np.inf,
])


def significand(text: str) -> str:
    """The significant digits of a decimal float text: sign, point, exponent and outer zeros dropped."""
    return text.lstrip("-").split("e")[0].replace(".", "").strip("0")


def check_text(block: np.ndarray, text: str) -> None:
    """``text`` has ``block``'s shape, and every field reads back to its double (NaN to a NaN) and has the
    significant digits of Python's ``repr``: the shortest that read back (CPython's own dtoa)."""
    lines = text.split("\n")
    assert lines[-1] == "" and len(lines) == len(block) + 1
    for row, line in zip(block, lines):
        fields = line.split(",")
        assert len(fields) == len(row)
        for x, field in zip(row.tolist(), fields):
            back = float(field)
            if np.isnan(x):
                assert np.isnan(back) and field == "nan"
            else:
                assert np.float64(back).view(np.uint64) == np.float64(x).view(np.uint64), (field, x)  # -0.0 too
                assert significand(field) == significand(repr(x)), (field, repr(x))


def random_doubles(n: int, seed: int = 8) -> np.ndarray:
    """Doubles from random bit patterns (every exponent, subnormals, NaNs with payloads), and ordinary ones."""
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2 ** 63, size=n, dtype=np.uint64) | (rng.integers(0, 2, size=n, dtype=np.uint64) << 63)
    return np.concatenate([bits.view(np.float64), rng.normal(size=n) * 10.0 ** rng.integers(-20, 20, size=n)])


@pytest.mark.parametrize("shape", [(1, len(TRICKY)), (len(TRICKY), 1), (3, len(TRICKY))])
def test_format_rows_gives_the_shortest_text_that_reads_back_on_tricky_values(shape):
    block = np.resize(TRICKY, shape)
    check_text(block, format_rows(block))
    assert format_rows(np.ascontiguousarray(block.T).T) == format_rows(block)  # a strided block too


def test_format_rows_gives_the_shortest_text_that_reads_back_on_random_bit_patterns():
    values = random_doubles(35_000)
    for rows, cols in ((1000, 35), (7, 5000), (1, 1)):
        block = values[: rows * cols].reshape(rows, cols)
        check_text(block, format_rows(block))
    assert format_rows(np.empty((0, 35))) == ""
    fields = format_rows(TRICKY[None, :]).rstrip("\n").split(",")
    assert fields[:2] == ["0", "-0"] and fields[-3:] == ["nan", "inf", "-inf"]
    shortest = dict(zip(TRICKY.tolist(), fields))  # a few by hand: fewer digits than %.17g's 17 where they do
    assert [float(shortest[x]) for x in (0.1, 1e300, 5e-324)] == [0.1, 1e300, 5e-324]
    assert significand(shortest[0.1]) == "1" and significand(shortest[1e300]) == "1"
    assert significand(shortest[1 / 3]) == "3" * 16
    assert significand(shortest[0.30000000000000004]) == "30000000000000004"


def test_streamed_and_written_csvs_read_back_bit_for_bit(tmp_path):
    """The CSV of CsvSink (blocks as a run streams them) and of write_csv: same bytes, every float read back
    exactly by pandas' round-trip parser and by numpy (NaN stays NaN, its payload is not kept)."""
    values = random_doubles(14_000)
    data = np.resize(np.concatenate([TRICKY, values]), (2001, 14))
    data[:, 1:7] = np.random.default_rng(1).normal(size=(2001, 6))  # the columns of the run summary: ordinary
    columns = ["time", "reference.qd[1]", "reference.qd[2]", "plant.q[1]", "plant.q[2]", "controller.tau[1]",
               "controller.tau[2]"] + [f"x[{i}]" for i in range(7)]
    sink = CsvSink(tmp_path / "streamed.csv")
    sink.open(columns)
    for k0 in (0, 1000, 2000):
        sink.write(data[k0:k0 + 1000])
    sink.close("ok")
    write_csv(tmp_path / "written.csv", columns, data)
    text = (tmp_path / "streamed.csv").read_text()
    assert text == (tmp_path / "written.csv").read_text() == ",".join(columns) + "\n" + format_rows(data)
    number = ~np.isnan(data)
    for back in (read_csv(tmp_path / "streamed.csv").to_numpy(),
                 np.loadtxt(tmp_path / "streamed.csv", delimiter=",", skiprows=1)):
        assert back.dtype == np.float64 and back.shape == data.shape
        assert np.array_equal(back[number].view(np.uint64), data[number].view(np.uint64))  # -0.0 included
        assert np.isnan(back[~number]).all()
