"""No exception from a callback ends a node: answered by its fallback, logged, throttled."""
import inspect

from hipwalk_control.ros.callback_guard import CALLBACK_ERROR_LOG_PERIOD_S, CallbackGuard


class _Logger:
    """What CallbackGuard asks of a node's logger: error lines, with their throttle."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, float]] = []

    def error(self, message: str, throttle_duration_sec: float) -> None:
        self.lines.append((message, throttle_duration_sec))


class _Node:
    def __init__(self) -> None:
        self.logger = _Logger()

    def get_logger(self) -> _Logger:
        return self.logger


def test_a_callback_that_raises_is_answered_by_its_fallback_logged_and_ends_nothing():
    node = _Node()
    guard = CallbackGuard(node)
    answered = []

    def on_sample(msg):
        if msg < 0:
            raise ValueError("piston position outside the lever geometry")
        return msg * 2

    guarded = guard.wrap(on_sample, answered.append)
    assert guarded(3) == 6 and not answered and not node.logger.lines
    assert guarded(-1) is None  # raised inside: not out of the callback
    assert answered == [-1] and guard.errors == 1
    (line, throttle), = node.logger.lines
    assert "unexpected error in " in line and "on_sample (1 so far), answered with the safe " \
        "state; the node runs on" in line
    assert "Traceback" in line and "ValueError: piston position outside the lever geometry" in line
    assert throttle == CALLBACK_ERROR_LOG_PERIOD_S
    # rclpy decides from the signature whether a callback gets the message info too.
    assert len(inspect.signature(guarded).parameters) == 1


def test_a_fallback_that_raises_too_is_said_and_still_ends_nothing():
    node = _Node()
    guard = CallbackGuard(node)

    def broken(*args):
        raise RuntimeError("fallback broken")

    assert guard.wrap(lambda: 1 / 0, broken)() is None
    assert guard.wrap(lambda: 1 / 0)() is None  # no fallback: logged only
    assert guard.errors == 2
    assert "its fallback failed too (RuntimeError: fallback broken)" in node.logger.lines[0][0]
    assert "ZeroDivisionError" in node.logger.lines[1][0]

