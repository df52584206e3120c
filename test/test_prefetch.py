"""flexrobot_sim.prefetch: a background thread a few items ahead, in order, errors passed on."""

import threading
import time

import pytest

from flexrobot_sim.prefetch import prefetch


def test_items_arrive_in_order_and_all_of_them():
    assert list(prefetch(iter(range(1000)), depth=3)) == list(range(1000))


def test_the_producer_runs_ahead_of_the_consumer_by_at_most_depth():
    produced = []

    def items():
        for i in range(20):
            produced.append(i)
            yield i

    gen = prefetch(items(), depth=2)
    assert next(gen) == 0
    time.sleep(0.2)                        # the producer fills the queue, then waits
    assert 2 <= len(produced) <= 4         # one handed out, two queued, one blocked in put
    gen.close()


def test_an_error_in_the_producer_reaches_the_consumer_after_the_good_items():
    def items():
        yield 1
        yield 2
        raise ArithmeticError("integrator diverged")

    got = []
    with pytest.raises(ArithmeticError, match="integrator diverged"):
        for item in prefetch(items()):
            got.append(item)
    assert got == [1, 2]


def test_closing_stops_the_producer_thread():
    def endless():
        i = 0
        while True:
            yield i
            i += 1

    before = {t.ident for t in threading.enumerate()}
    gen = prefetch(endless(), depth=2)
    assert next(gen) == 0
    gen.close()
    left = [t for t in threading.enumerate() if t.ident not in before and t.name == "prefetch"]
    assert left == []


def test_depth_must_be_positive():
    with pytest.raises(ValueError, match="depth"):
        list(prefetch(iter([1]), depth=0))
