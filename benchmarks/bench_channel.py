# Cost per tick of the delay channel beside a bare collections.deque append/popleft.
"""Time the channel's hot path: send + receive per tick, both directions and one direction.

Usage: ``python -m benchmarks.bench_channel --ticks 200000 --delay case1``. The payload is a
4-vector (``z = [q; dq]``). The baseline is ``deque.append`` + ``deque.popleft`` on a deque
holding as many items as the delay in ticks, measured in the same run. Each figure is the
best of ``--repeat`` runs; one machine and one run are not a benchmark.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import deque
from collections.abc import Callable, Sequence

import numpy as np

from teleop_gym.channel import Channel, make_channel


def _best(run: Callable[[int], None], ticks: int, repeat: int) -> float:
    """Best time per tick over ``repeat`` runs, in microseconds."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        run(ticks)
        best = min(best, time.perf_counter() - start)
    return best / ticks * 1e6


def _both_directions(channel: Channel, payload: np.ndarray) -> Callable[[int], None]:
    def run(ticks: int) -> None:
        channel.reset(np.random.default_rng(0))
        fs, fr = channel.forward.send, channel.forward.receive
        bs, br = channel.backward.send, channel.backward.receive
        for n in range(ticks):
            fs(n, payload)
            bs(n, payload)
            fr(n)
            br(n)

    return run


def _one_direction(channel: Channel, payload: np.ndarray) -> Callable[[int], None]:
    def run(ticks: int) -> None:
        link = channel.forward
        link.reset(np.random.default_rng(0))
        send, receive = link.send, link.receive
        for n in range(ticks):
            send(n, payload)
            receive(n)

    return run


def _bare_deque(depth: int, payload: np.ndarray) -> Callable[[int], None]:
    def run(ticks: int) -> None:
        queue = deque([payload] * depth)
        append, popleft = queue.append, queue.popleft
        for _ in range(ticks):
            append(payload)
            popleft()

    return run


def run(ticks: int = 200_000, delay: object = "case1", repeat: int = 3) -> dict[str, float]:
    """The figures (microseconds per tick) for a channel built from ``delay``."""
    channel = make_channel(delay)
    payload = np.zeros(4)
    depth = max(1, round(channel.t_max / channel.dt))
    both = _best(_both_directions(channel, payload), ticks, repeat)
    one = _best(_one_direction(channel, payload), ticks, repeat)
    bare = _best(_bare_deque(depth, payload), ticks, repeat)
    return {
        "both_directions_us": both,
        "one_direction_us": one,
        "deque_us": bare,
        "ratio_one_direction": one / bare,
        "ratio_both_directions": both / bare,
    }


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=200_000, help="ticks per timed run")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs, best is kept")
    parser.add_argument(
        "--delay",
        default="case1",
        help='a delay spec: a number (s), a name, or JSON (e.g. \'{"delay": 0.3, "loss": 0.1}\')',
    )
    args = parser.parse_args(argv)
    try:
        delay = json.loads(args.delay)
    except json.JSONDecodeError:
        delay = args.delay
    figures = run(args.ticks, delay, args.repeat)
    print(f"delay spec {args.delay!r}, {args.ticks} ticks, best of {args.repeat}")
    print(f"channel, send + receive, both directions: {figures['both_directions_us']:8.3f} us/tick")
    print(f"channel, send + receive, one direction:   {figures['one_direction_us']:8.3f} us/tick")
    print(f"bare deque append + popleft:              {figures['deque_us']:8.3f} us/op")
    print(
        f"ratio to the deque: one direction {figures['ratio_one_direction']:.1f}x, "
        f"both directions {figures['ratio_both_directions']:.1f}x"
    )
    return figures


if __name__ == "__main__":
    main()
