"""jaxgran's error types, in a module that imports nothing heavy, so that the command line can
report an error (or an interrupt) that happens while JAX itself is still loading."""


class ConfigError(ValueError):
    """Bad scene or run input.  The message names field, value and allowed range."""


class SimulationError(RuntimeError):
    """A numerical failure, with the step, the particle and the quantity."""

    def __init__(self, msg, step=None, particle=None, quantity=None, member=None):
        super().__init__(msg)
        self.step, self.particle, self.quantity, self.member = step, particle, quantity, member


# ---------------------------------------------------------------- interrupts
# Python raises KeyboardInterrupt wherever the main thread happens to be when SIGINT arrives:
# inside an import (numpy then fails with an unrelated error), inside a garbage-collector
# callback (where the exception is printed and dropped, and the run goes on), inside h5py's
# deallocators.  The command line therefore only notes the signal, and the run loops stop at
# their next safe point (between chunks, between settling stages, between cases), which is
# where the interrupt would have been seen anyway: a jitted chunk cannot be cut short.
_pending = []


def interrupt_pending() -> bool:
    return bool(_pending)


def check_interrupt():
    """Raise KeyboardInterrupt here if an interrupt was noted (see :func:`defer_interrupts`)."""
    if _pending:
        raise KeyboardInterrupt


def defer_interrupts():
    """In a process of jaxgran's own (the ``jaxgran`` command, never on import): SIGINT and
    SIGTERM are noted, and the run stops at its next safe point with its last checkpoint; a
    second signal interrupts at once."""
    import os
    import signal

    def on_signal(signum, frame):
        if _pending:
            raise KeyboardInterrupt
        _pending.append(signum)
        os.write(2, b"\njaxgran: interrupt noted: stopping at the next safe point "
                    b"(again to stop at once)\n")

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
