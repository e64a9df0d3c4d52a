"""Progress as its reader can use it (`smactl.progress`): a bar on a terminal, one line per
phase anywhere else; through the CLI, `smactl identify` says the protocol's length first."""

from __future__ import annotations

import fcntl
import io
import os
import pty
import re
import struct
import subprocess
import sys
import termios

from smactl.progress import Phase, phases


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_off_a_terminal_one_line_per_phase_and_no_bar():
    out = io.StringIO()
    with Phase("protocol", 100, "step", stream=out) as p:
        for k in range(0, 101, 10):
            p.update(k)
    lines = out.getvalue().splitlines()
    assert len(lines) == 1 and re.fullmatch(r"protocol: 100 steps in \d+\.\d s", lines[0]), lines
    assert "\r" not in out.getvalue() and "%" not in out.getvalue()


def test_on_a_terminal_a_bar_and_no_line():
    out = Tty()
    with Phase("fit", 10, "curve", stream=out) as p:
        for k in range(11):
            p.update(k)
    text = out.getvalue()
    assert "fit" in text and "\r" in text  # tqdm's bar, redrawn in place
    assert not re.search(r"fit: 10 curves in", text)


def test_phases_close_each_label_once_and_the_rest_on_close(capsys):
    report = phases(units={"b": "curve"})
    for k in range(5):
        report("a", k + 1, 5)  # done: closed at 5 of 5
    report("b", 3, 10)  # stopped short
    assert re.fullmatch(r"a: 5 steps in \d+\.\d s\n", capsys.readouterr().err)
    report.close()
    report.close()  # once only
    assert re.fullmatch(r"b: 3 curves in \d+\.\d s\n", capsys.readouterr().err)


def test_disabled_says_nothing():
    out = io.StringIO()
    with Phase("x", 3, stream=out, enabled=False) as p:
        p.update(3)
    assert out.getvalue() == ""


def _identify(tmp_path, tty: bool) -> str:
    argv = [sys.executable, "-m", "smactl.cli", "identify", "--levels", "3", "--starts", "1"]
    argv += ["--out", str(tmp_path / f"m{tty}.json")]
    if not tty:
        r = subprocess.run(argv, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        return r.stderr
    leader, follower = pty.openpty()  # stderr a terminal, as a person runs it: 24 x 100
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=follower)
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    assert proc.wait(timeout=600) == 0
    os.close(leader)
    return b"".join(chunks).decode(errors="replace")


def test_identify_off_a_terminal_says_its_length_first_then_a_line_per_phase(tmp_path):
    err = _identify(tmp_path, tty=False).splitlines()
    assert re.fullmatch(
        r"identify wire: 6 curves, [\d.]+ min of protocol \(\d+ periods of "
        r"30 ms\), then the fit",
        err[0],
    ), err
    assert re.fullmatch(r"identify wire: protocol: \d+ steps in [\d.]+ s", err[1]), err
    assert re.fullmatch(r"identify wire: fit: \d+ curves in [\d.]+ s", err[2]), err
    assert len(err) == 3, err


def test_identify_on_a_terminal_draws_bars_for_both_phases(tmp_path):
    err = _identify(tmp_path, tty=True)
    assert "identify wire: protocol" in err and "identify wire: fit" in err and "\r" in err
    assert " steps in " not in err  # the lines are for logs, not for a terminal
