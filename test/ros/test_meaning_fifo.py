"""ros.fifo: close wakes every waiting taker, not one."""
import threading

from fpc_ros.ros.fifo import FifoSlot, LatestSlot


def test_close_wakes_every_blocked_take():
    for slot in (FifoSlot(3), LatestSlot()):
        got, started = [], threading.Barrier(4)

        def taker():
            started.wait()
            got.append(slot.take(timeout_s=60.0))

        threads = [threading.Thread(target=taker, daemon=True) for _ in range(3)]
        for t in threads:
            t.start()
        started.wait()
        while len(slot._cond._waiters) < 3:   # every taker waits on the condition
            threading.Event().wait(0.001)
        slot.close()
        for t in threads:
            t.join(timeout=10.0)
        assert not any(t.is_alive() for t in threads) and got == [None, None, None]
