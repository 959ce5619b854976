"""Loss from DDS's publication sequence numbers."""
from hipwalk_bringup.ros import reception


def test_reception_stats_from_publication_numbers():
    stats = reception.ReceptionStats()
    for n in (1, 2, 3, 4):
        stats.update(n)
    assert stats.as_dict()["lost_between"] == 0 and stats.as_dict()["missed_before_first"] == 0
    stats = reception.ReceptionStats()
    for n in (4, 5, 8, 9):
        stats.update(n)
    d = stats.as_dict()
    assert (d["received"], d["missed_before_first"], d["lost_between"]) == (4, 3, 2)
    stats.update(6)  # a second publisher: the numbers no longer tell loss
    assert stats.as_dict()["ordered"] is False and stats.as_dict()["lost_between"] is None
