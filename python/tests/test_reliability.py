"""What no call may do: ignore Ctrl-C, abort the interpreter when memory runs out, write a
file whose header wrapped, leave a partial output."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

import pantilt


def run_and_interrupt(tmp_path, body: str, after: float = 1.0, sig=signal.SIGINT):
    """Runs `body` in a fresh interpreter, sends it `sig` after `after` seconds, and returns
    (seconds from the signal to its end, exit status, stderr)."""
    script = tmp_path / "job.py"
    script.write_text(
        textwrap.dedent(
            """
            import sys, pantilt
            print("ready", flush=True)
            try:
            {body}
            except KeyboardInterrupt:
                print("KeyboardInterrupt", flush=True)
                sys.exit(7)
            """
        ).format(body=textwrap.indent(textwrap.dedent(body), "    "))
    )
    p = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    time.sleep(after)
    assert p.poll() is None, "the call ended before the signal: " + p.stderr.read()
    t = time.monotonic()
    p.send_signal(sig)
    try:
        out, err = p.communicate(timeout=5)
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail("still running 5 s after the signal")
    return time.monotonic() - t, p.returncode, out, err


def test_ctrl_c_stops_a_convert_and_leaves_nothing(tmp_path):
    # /dev/zero as f32 records reads without end (every sample a "no return").
    seconds, code, out, err = run_and_interrupt(
        tmp_path, "pantilt.convert('/dev/zero', 'o.ply', layout='f32')"
    )
    assert code == 7 and "KeyboardInterrupt" in out, err
    assert seconds < 1.0, seconds
    assert sorted(os.listdir(tmp_path)) == ["job.py"], os.listdir(tmp_path)


def test_ctrl_c_stops_a_read(tmp_path):
    seconds, code, out, err = run_and_interrupt(
        tmp_path, "pantilt.read('/dev/zero', layout='f32')", after=0.5
    )
    assert code == 7 and "KeyboardInterrupt" in out, err
    assert seconds < 1.0, seconds


def test_ctrl_c_stops_a_register(tmp_path):
    # Registration works on rayon's threads only (the stations read side by side, the pairs
    # searched): the signal is seen on the main thread and must still stop them.
    import numpy as np
    from test_site import station_scan, write

    rng = np.random.default_rng(5)
    spots = [([0.0, 0.0, 0.0], 0.0), ([1.6, 1.2, 0.05], 35.0), ([-1.4, -0.9, -0.1], -120.0),
             ([2.0, -1.0, 0.0], 80.0), ([-1.0, 1.5, 0.1], 170.0)]
    for k, (position, yaw) in enumerate(spots):
        write(tmp_path / f"s{k}.csv", station_scan(rng, position, yaw))
    scans = [f"s{k}.csv" for k in range(len(spots))]
    seconds, code, out, err = run_and_interrupt(tmp_path, f"pantilt.register({scans!r})", after=0.5)
    assert code == 7 and "KeyboardInterrupt" in out, err
    assert seconds < 1.0, seconds


def test_a_signal_during_a_call_is_never_lost(tmp_path):
    # The exception a handler raises while a call works is the call's, even where the work
    # ends without looking at its cancel token again (it then returned its result, and the
    # exception was dropped). A signal at a random moment of each of several calls: every one
    # must raise.
    import threading

    import numpy as np
    from test_site import TRUTH, station_scan, write

    rng = np.random.default_rng(9)
    scans = []
    for k, (position, yaw) in enumerate(TRUTH):
        scans.append(tmp_path / f"s{k}.csv")
        write(scans[-1], station_scan(rng, position, yaw))
    t = time.monotonic()
    pantilt.register(scans)
    seconds = time.monotonic() - t

    class Stop(Exception):
        pass

    def stop(signum, frame):
        raise Stop()

    before = signal.signal(signal.SIGINT, stop)
    lost = []
    try:
        for trial in range(12):
            delay = rng.uniform(0.05, 0.95) * seconds
            timer = threading.Timer(delay, os.kill, (os.getpid(), signal.SIGINT))
            try:
                try:
                    timer.start()
                    pantilt.register(scans)
                finally:
                    # The signal comes within the trial, whatever this call's time: one that
                    # comes after the call raises here or in the sleep.
                    timer.join()
                time.sleep(0.2)
            except Stop:
                continue
            lost.append(round(delay, 3))
    finally:
        signal.signal(signal.SIGINT, before)
    assert not lost, f"signals lost at {lost} s into a {seconds:.2f} s call"


def test_a_read_beyond_memory_is_a_memory_error(tmp_path):
    # Under a limit on the address space (Linux overcommits otherwise), reading an endless
    # input raises MemoryError where Python code can catch it, instead of aborting.
    script = tmp_path / "mem.py"
    script.write_text(
        textwrap.dedent(
            """
            import resource, pantilt
            resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
            try:
                pantilt.read('/dev/zero', layout='f32')
            except MemoryError as e:
                print("MemoryError:", e)
            """
        )
    )
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "MemoryError: /dev/zero: not enough memory to hold" in p.stdout, p.stdout + p.stderr


def test_a_grid_no_file_holds_is_a_value_error(tmp_path):
    (tmp_path / "s.csv").write_text("distance,pan,tilt\n1,0,0\n1,1,0\n")
    for grid in [(5, 7378697629483820647), (0, 2), (1 << 33, 1)]:
        with pytest.raises(ValueError, match="cannot be written: each side must be 1 to 4294967295 points"):
            pantilt.convert(tmp_path / "s.csv", tmp_path / "o.pcd", grid=grid)
    assert not (tmp_path / "o.pcd").exists()
