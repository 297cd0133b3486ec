"""The virtual-time loop keeps going past 2**24 s (194 days) of mission time: a ~100k-brick wall
built by 3 UAVs takes over a year."""

import asyncio

from skymason.mission.virtual_time import VirtualTimeLoop, run_virtual


def test_timers_still_fire_past_two_to_the_24_seconds():
    async def nap_then_tick():
        await asyncio.sleep(2**24 - 10)
        for _ in range(100):
            await asyncio.sleep(0.5)
        await asyncio.sleep(4e8)
        await asyncio.sleep(1e-9)
        return asyncio.get_running_loop().time()

    assert run_virtual(nap_then_tick()) >= 2**24 + 40 + 4e8


def test_the_resolution_is_one_nanosecond_while_it_can_be():
    loop = VirtualTimeLoop()
    try:
        for t_s in (0.0, 1e3, 4e6, 8e6, 2**23 + 1.0, 2**24 - 1.0):
            loop._now_ns = int(t_s * 1e9)
            assert loop.time() + loop._clock_resolution == loop.time() + 1e-9
    finally:
        loop.close()
