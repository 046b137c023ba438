"""The progress bar shows on a terminal and not in a pipe."""

import os
import pty
import subprocess
import sys


def _run(tmp_path, stderr_is_tty):
    cmd = [sys.executable, "-m", "cmmvib.cli.main", "run", "--case", "none", "--set", "motion.cycles=1",
           "--out", str(tmp_path / ("tty" if stderr_is_tty else "pipe"))]
    if not stderr_is_tty:
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        assert done.returncode == 0, done.stderr
        return done.stderr
    master, slave = pty.openpty()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=slave, close_fds=True)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    proc.communicate()
    os.close(master)
    assert proc.returncode == 0
    return b"".join(chunks).decode(errors="replace")


def test_progress_bar_on_a_terminal_only(tmp_path):
    on_tty = _run(tmp_path, True)
    in_pipe = _run(tmp_path, False)
    assert "case none" in on_tty and "100%" in on_tty
    assert "100%" not in in_pipe and "[#" not in in_pipe
