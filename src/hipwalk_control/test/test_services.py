"""A service request sent again while unanswered (a dropped first response)."""
from rclpy.task import Future

from hipwalk_control.ros.services import call_until_answered


def test_an_unanswered_request_is_sent_again_and_the_first_answer_is_taken():
    sent: list[Future] = []

    def send() -> Future:
        sent.append(Future())
        return sent[-1]

    def spin() -> None:  # the server answers only the second request
        if len(sent) == 2 and not sent[1].done():
            sent[1].set_result("answer")

    assert call_until_answered(send, spin, 5.0, 0.01) == "answer"
    assert len(sent) == 2
    sent.clear()
    assert call_until_answered(send, lambda: None, 0.05, 0.01) is None  # never answered
    assert len(sent) >= 2  # sent again, to the bound

