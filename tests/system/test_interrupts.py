"""engage.system.interrupts: SIGINT and SIGTERM raise Interrupt inside the block, not outside."""

import os
import signal
import threading

import pytest

from engage.system.interrupts import Interrupt, stop_on_signals


@pytest.mark.parametrize(("number", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_in_the_block_raises_interrupt_with_its_exit_status(number, status):
    with pytest.raises(Interrupt) as caught, stop_on_signals():
        os.kill(os.getpid(), number)
    assert caught.value.signal_number == number
    assert caught.value.exit_status == status
    assert caught.value.name == signal.Signals(number).name


def test_the_previous_handlers_come_back():
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with stop_on_signals():
        assert signal.getsignal(signal.SIGTERM) not in before
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_outside_the_main_thread_the_block_runs_unchanged():
    seen = []

    def body():
        with stop_on_signals():
            seen.append(signal.getsignal(signal.SIGTERM))

    before = signal.getsignal(signal.SIGTERM)
    thread = threading.Thread(target=body)
    thread.start()
    thread.join()
    assert seen == [before]


def test_interrupt_is_not_an_exception():
    """``except Exception`` in library code must not swallow it, as with KeyboardInterrupt."""
    assert not issubclass(Interrupt, Exception)
