"""The virtual-time event loop (rtdpd.sim.virtual_time): it jumps to its next timer instead of
sleeping, rtdpd.clock reads the same seconds, executors run inline, sockets still work, and the
same program gives the same trace every time."""

from __future__ import annotations

import asyncio
import random
import socket
import threading

import pytest

from rtdpd import clock
from rtdpd.sim.virtual_time import InlineExecutor, VirtualClock, VirtualTimeLoop, run_virtual


def test_an_hour_of_sleep_is_one_jump_and_clock_reads_the_loop() -> None:
    async def main() -> tuple[float, float, float, int]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualTimeLoop)
        t0 = loop.time()
        await asyncio.sleep(3600.0)
        return t0, loop.time(), clock.now(), loop.virtual.jumps

    t0, t1, now, jumps = run_virtual(main(), start_s=100.0)
    assert t0 == 100.0 and t1 == pytest.approx(3700.0, abs=1e-6) and now == t1
    assert jumps == 1
    assert not clock.simulated()  # the real clock is back after the run


def test_timers_fire_in_order_at_their_virtual_times() -> None:
    async def main() -> list[tuple[str, float]]:
        loop = asyncio.get_running_loop()
        fired: list[tuple[str, float]] = []

        async def after(name: str, s: float) -> None:
            await asyncio.sleep(s)
            fired.append((name, round(loop.time(), 9)))

        await asyncio.gather(after("c", 2.5), after("a", 0.5), after("b", 1.0))
        return fired

    assert run_virtual(main()) == [("a", 0.5), ("b", 1.0), ("c", 2.5)]


def test_timeouts_expire_in_virtual_time() -> None:
    async def main() -> float:
        loop = asyncio.get_running_loop()
        never: asyncio.Future[None] = loop.create_future()
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(never, 10.0)
        return loop.time()

    assert run_virtual(main()) == pytest.approx(10.0, abs=1e-6)


def test_executors_run_inline_and_take_no_simulated_time() -> None:
    async def main() -> tuple[int, str, float]:
        loop = asyncio.get_running_loop()
        ident = await asyncio.to_thread(threading.get_ident)
        pool = InlineExecutor.factory(1, "mission")
        name = await loop.run_in_executor(pool, lambda: threading.current_thread().name)
        with pytest.raises(ZeroDivisionError):
            await loop.run_in_executor(pool, lambda: 1 / 0)
        return ident, name, loop.time()

    ident, name, t = run_virtual(main())
    assert ident == threading.get_ident() and name == threading.current_thread().name and t == 0.0


def test_sockets_are_polled_while_the_clock_jumps() -> None:
    """A datagram already waiting is delivered before the clock jumps past a pending timer."""

    async def main() -> tuple[bytes, float]:
        loop = asyncio.get_running_loop()
        a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        a.setblocking(False)
        b.setblocking(False)
        got: asyncio.Future[bytes] = loop.create_future()
        loop.add_reader(b.fileno(), lambda: got.done() or got.set_result(b.recv(64)))
        loop.call_later(5.0, a.send, b"ping")
        try:
            data = await asyncio.wait_for(got, 30.0)
            return data, loop.time()
        finally:
            loop.remove_reader(b.fileno())
            a.close()
            b.close()

    data, t = run_virtual(main())
    assert data == b"ping" and t == pytest.approx(5.0, abs=1e-6)


def test_another_thread_can_wake_a_loop_with_no_timers() -> None:
    async def main() -> str:
        loop = asyncio.get_running_loop()
        got: asyncio.Future[str] = loop.create_future()
        threading.Thread(target=lambda: loop.call_soon_threadsafe(got.set_result, "woken")).start()
        return await got

    assert run_virtual(main()) == "woken"


def _program(seed: int) -> list[tuple[int, float]]:
    """Tasks with random sleeps and hand-offs: their interleaving is the trace."""

    async def main() -> list[tuple[int, float]]:
        loop = asyncio.get_running_loop()
        rng = random.Random(seed)
        trace: list[tuple[int, float]] = []
        queue: asyncio.Queue[int] = asyncio.Queue()

        async def worker(k: int) -> None:
            for _ in range(20):
                await asyncio.sleep(rng.uniform(0.0, 0.3))
                await queue.put(k)
                trace.append((k, round(loop.time(), 9)))

        async def consumer() -> None:
            for _ in range(60):
                k = await queue.get()
                trace.append((-k, round(loop.time(), 9)))

        await asyncio.gather(worker(1), worker(2), worker(3), consumer())
        return trace

    return run_virtual(main())


def test_same_seed_same_trace_other_seed_another() -> None:
    first, again, other = _program(7), _program(7), _program(8)
    assert first == again
    assert first != other
    assert len(first) == 120


def test_a_clock_can_be_shared_and_never_runs_back() -> None:
    virtual = VirtualClock(1.0)
    virtual.advance(-5.0)
    assert virtual.now() == 1.0 and virtual.jumps == 0
    loop = VirtualTimeLoop(virtual)
    try:
        virtual.advance(2.0)
        assert loop.time() == 3.0
    finally:
        loop.close()
