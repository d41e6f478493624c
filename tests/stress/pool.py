"""A small pool of long-lived ``load_bank`` worker processes with a per-load timeout.

Each worker (:mod:`stress._load_worker`) loads many files, one at a time, and answers
one JSON line per file. A worker whose pipe closes (segfault, abort, any death) has
crashed on the file it held; one that does not answer within ``timeout`` seconds is
killed and counted as a hang. Either way it is restarted and the campaign goes on.
"""

from __future__ import annotations

import json
import os
import selectors
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator

from .common import child_env


class _Worker:
    def __init__(self, reference: str, stderr):
        self.proc = subprocess.Popen([sys.executable, "-m", "stress._load_worker", reference],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=stderr,
                                     env=child_env(), text=True, bufsize=1)
        self.task = None  # (id, payload) in flight
        self.deadline = 0.0
        ready = self.proc.stdout.readline()
        if not ready or not json.loads(ready).get("ready"):
            raise RuntimeError(f"load worker did not start (exit code {self.proc.wait()})")

    def send(self, task_id: int, path: str, payload, timeout: float) -> None:
        self.task = (task_id, payload)
        self.deadline = time.monotonic() + timeout
        self.proc.stdin.write(json.dumps({"id": task_id, "path": path}) + "\n")
        self.proc.stdin.flush()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stdout):
            try:
                pipe.close()
            except OSError:  # a dead worker's stdin may refuse the flush
                pass


class LoadPool:
    """Workers that load bank files and compare them with a reference bank.

    Parameters
    ----------
    reference : path
        The original bank (what an unharmed file must load as).
    workers : int
        Processes.
    timeout : float
        Seconds one load may take before its worker is killed (a hang).
    stderr : file or None
        Where the workers' stderr goes (default: discarded).
    """

    def __init__(self, reference, workers: int = 2, timeout: float = 10.0, stderr=None):
        self.reference = os.fspath(reference)
        self.timeout = float(timeout)
        self.stderr = subprocess.DEVNULL if stderr is None else stderr
        self.restarts = 0
        self._workers = [_Worker(self.reference, self.stderr) for _ in range(max(1, int(workers)))]

    def close(self) -> None:
        for w in self._workers:
            w.stop()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _replace(self, i: int) -> None:
        self._workers[i].stop()
        self._workers[i] = _Worker(self.reference, self.stderr)
        self.restarts += 1

    def run(self, tasks: Iterable[tuple[int, str, object]], done: Callable[[int, object, dict], None]) -> None:
        """Load every ``(id, path, payload)`` of ``tasks``; call ``done(id, payload, result)``.

        ``result`` is the worker's answer, or ``{"outcome": "crash", "detail": exit code}``,
        or ``{"outcome": "hang", "detail": seconds}``. ``tasks`` is consumed lazily: a file
        may be created just before it is yielded and removed in ``done``.
        """
        todo: Iterator = iter(tasks)
        exhausted = False
        sel = selectors.DefaultSelector()
        try:
            while True:
                for i, w in enumerate(self._workers):
                    if w.task is None and not exhausted:
                        nxt = next(todo, None)
                        if nxt is None:
                            exhausted = True
                            break
                        try:
                            w.send(nxt[0], nxt[1], nxt[2], self.timeout)
                        except (BrokenPipeError, OSError):
                            w.task = (nxt[0], nxt[2])
                            self._finish_dead(i, done)
                busy = [(i, w) for i, w in enumerate(self._workers) if w.task is not None]
                if not busy:
                    return
                for i, w in busy:
                    sel.register(w.proc.stdout, selectors.EVENT_READ, i)
                wait = max(0.0, min(w.deadline for _, w in busy) - time.monotonic())
                events = sel.select(timeout=wait)
                for key, _ in events:
                    i = key.data
                    w = self._workers[i]
                    line = w.proc.stdout.readline()
                    if not line:
                        self._finish_dead(i, done)
                        continue
                    res = json.loads(line)
                    task_id, payload = w.task
                    if res.get("id") != task_id:
                        raise RuntimeError(f"worker answered task {res.get('id')} for {task_id}")
                    w.task = None
                    done(task_id, payload, res)
                for key in list(sel.get_map().values()):
                    sel.unregister(key.fileobj)
                now = time.monotonic()
                for i, w in enumerate(self._workers):
                    if w.task is not None and now >= w.deadline:
                        task_id, payload = w.task
                        self._replace(i)
                        done(task_id, payload, {"outcome": "hang", "detail": f"> {self.timeout:g} s"})
        finally:
            sel.close()

    def _finish_dead(self, i: int, done) -> None:
        w = self._workers[i]
        task_id, payload = w.task
        code = w.proc.wait()
        self._replace(i)
        done(task_id, payload, {"outcome": "crash", "detail": f"exit code {code}"})
