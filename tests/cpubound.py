"""Child processes bounded by CPU time, never by wall time (issue 26, item 7).

A test must not fail because the machine is busy: at load 10 on 2 cores a run takes five
times its idle wall time, but the same CPU time. So every hang bound in the tests is a
bound on the CPU time of the child and its descendants, and a second bound catches a child
that is blocked (a FIFO, a lock): it is killed when the process tree has used no CPU at all
for ``IDLE_SECONDS`` of wall time. A runnable process gets some CPU in any such window
however loaded the machine is, so neither bound depends on the load.

- ``watch(pid, ...)`` waits for a child (``os.wait4``), killing it (and its process group)
  past the bounds; it returns the wait status, the child's rusage (its own CPU time plus
  that of the descendants it waited for) and why it was killed, if it was.
- ``run(cmd, ...)`` is ``subprocess.run`` with these bounds instead of ``timeout``, and
  ``cpu_seconds`` on the result.
- ``wait(proc, ...)`` is ``proc.wait()`` with these bounds; ``signal_at_cpu(proc, s)``
  signals a child once it has used ``s`` CPU seconds (the kill moments of the fault tests).
- ``tree_cpu(pid)`` is the CPU time used so far by a live process and its descendants
  (Linux ``/proc``; ``None`` elsewhere, where only the per-process ``RLIMIT_CPU`` that
  ``run`` sets and a generous wall backstop remain).
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

IDLE_SECONDS = 120.0
"""A child whose process tree uses no CPU for this long (wall) is blocked: it is killed."""
NO_PROC_BACKSTOP = 3600.0
"""Without /proc (no live CPU time): the wall time after which a child is killed anyway."""
_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_PROC = Path("/proc/self/stat").exists()


def _stat_cpu(pid: int) -> float | None:
    """utime + stime + cutime + cstime (s) of ``pid`` from /proc/PID/stat, None if gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()  # after "pid (comm) "
    return sum(int(v) for v in fields[11:15]) / _TICK


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return out
    for task in tasks:
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except (OSError, ValueError):
            continue
    return out


def descendants(pid: int) -> list[int]:
    """The live descendants of ``pid`` (Linux /proc; [] elsewhere)."""
    found: list[int] = []
    todo = _children(pid)
    while todo:
        c = todo.pop()
        if c not in found:
            found.append(c)
            todo += _children(c)
    return found


def tree_cpu(pid: int) -> float | None:
    """CPU seconds used so far by ``pid`` and its descendants (live and reaped), or None
    without /proc."""
    if not _PROC:
        return None
    own = _stat_cpu(pid)
    if own is None:
        return None
    return own + sum(_stat_cpu(c) or 0.0 for c in descendants(pid))


def rusage_cpu(ru: resource.struct_rusage) -> float:
    return ru.ru_utime + ru.ru_stime


def kill_tree(pid: int, group: bool) -> None:
    """SIGKILL ``pid``, its descendants and (``group``) its process group."""
    for p in [pid, *descendants(pid)]:
        try:
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass
    if group:
        try:
            os.killpg(pid, signal.SIGKILL)
        except OSError:
            pass


@dataclass(frozen=True)
class Waited:
    returncode: int
    """The exit code, or -N for a child ended by signal N."""
    cpu_seconds: float
    """CPU time (user + system) of the child and the descendants it waited for (NaN when
    the child had already been reaped by someone else)."""
    killed: str | None
    """Why the child was killed (over its CPU bound, or blocked), None if it ended."""
    maxrss_mb: float


def watch(pid: int, *, cpu_limit: float, idle_seconds: float = IDLE_SECONDS,
          group: bool = False) -> Waited:
    """Wait for child ``pid``; kill it beyond ``cpu_limit`` CPU seconds (its tree) or after
    ``idle_seconds`` of wall time without any CPU use. ``group``: the child leads its own
    process group (killed with it)."""
    killed: str | None = None
    last_cpu, last_change = -1.0, time.monotonic()
    started = last_change
    delay = 0.001
    while True:
        wpid, status, ru = os.wait4(pid, os.WNOHANG)
        if wpid == pid:
            break
        now = time.monotonic()
        cpu = tree_cpu(pid)
        if killed is None:
            if cpu is not None and cpu > cpu_limit:
                killed = f"used more than {cpu_limit:g} s of CPU time"
            elif cpu is not None and cpu > last_cpu:
                last_cpu, last_change = cpu, now
            elif cpu is not None and now - last_change > idle_seconds:
                killed = f"blocked: no CPU time used for {idle_seconds:g} s"
            elif cpu is None and now - started > NO_PROC_BACKSTOP:
                killed = f"still running after {NO_PROC_BACKSTOP:g} s (no /proc to read its " \
                         "CPU time)"
            if killed is not None:
                kill_tree(pid, group)
                _, status, ru = os.wait4(pid, 0)
                break
        time.sleep(delay)
        delay = min(2 * delay, 0.05)
    return Waited(os.waitstatus_to_exitcode(status), rusage_cpu(ru), killed,
                  ru.ru_maxrss / 1024)


def cpu_rlimit(seconds: float) -> None:
    """In a child: the kernel's own bound, per process (SIGXCPU, then SIGKILL)."""
    soft = int(seconds) + 2
    resource.setrlimit(resource.RLIMIT_CPU, (soft, soft + 3))


@dataclass(frozen=True)
class Completed:
    args: list[str]
    returncode: int
    stdout: str | bytes
    stderr: str | bytes
    cpu_seconds: float
    killed: str | None


def run(cmd: list[str], *, cpu_limit: float, idle_seconds: float = IDLE_SECONDS,
        check: bool = False, text: bool = False, **popen) -> Completed:
    """``subprocess.run(cmd, capture_output=True)`` bounded by CPU time (see the module).

    Every process of the run gets ``RLIMIT_CPU`` (``cpu_limit``), and the whole tree is
    killed when it used ``cpu_limit`` CPU seconds together or no CPU for ``idle_seconds``.
    ``killed`` says why; ``check`` raises ``AssertionError`` for a kill or a non-zero exit.
    """
    import tempfile

    with tempfile.TemporaryFile() as fo, tempfile.TemporaryFile() as fe:
        proc = subprocess.Popen(cmd, stdout=fo, stderr=fe, start_new_session=True,
                                preexec_fn=lambda: cpu_rlimit(cpu_limit), **popen)
        try:
            w = watch(proc.pid, cpu_limit=cpu_limit, idle_seconds=idle_seconds, group=True)
        except BaseException:
            kill_tree(proc.pid, True)
            proc.wait()
            raise
        proc.returncode = w.returncode  # reaped by watch
        fo.seek(0)
        fe.seek(0)
        out, err = fo.read(), fe.read()
    res = Completed(list(map(str, cmd)), w.returncode,
                    out.decode(errors="replace") if text else out,
                    err.decode(errors="replace") if text else err, w.cpu_seconds, w.killed)
    if check:
        assert w.killed is None and w.returncode == 0, (
            f"{' '.join(res.args)[:300]}: {w.killed or f'exit {w.returncode}'}\n"
            f"{res.stderr[-2000:]!s}")
    return res


def wait(proc: subprocess.Popen, *, cpu_limit: float, idle_seconds: float = IDLE_SECONDS,
         group: bool = False) -> Waited:
    """``proc.wait()`` bounded by CPU time (``watch``); sets ``proc.returncode``."""
    if proc.returncode is not None:  # already reaped (e.g. by proc.poll())
        return Waited(proc.returncode, float("nan"), None, float("nan"))
    w = watch(proc.pid, cpu_limit=cpu_limit, idle_seconds=idle_seconds, group=group)
    proc.returncode = w.returncode
    return w


def signal_at_cpu(proc: subprocess.Popen, seconds: float, sig: int = signal.SIGKILL, *,
                  poll: float = 0.002) -> float | None:
    """Send ``sig`` to ``proc`` once it has used ``seconds`` of CPU time; return the CPU
    time it had used then, or None when it ended first (it is not reaped). The moment is
    in CPU time, so that it falls at the same point of the run however loaded the machine
    is (a wall-clock moment drifts with the load)."""
    while proc.poll() is None:
        cpu = tree_cpu(proc.pid)
        if cpu is None:  # no /proc: fall back to the wall clock at an idle machine's pace
            time.sleep(seconds)
            cpu = seconds
        if cpu >= seconds:
            if proc.poll() is not None:
                return None
            proc.send_signal(sig)
            return cpu
        time.sleep(poll)
    return None
