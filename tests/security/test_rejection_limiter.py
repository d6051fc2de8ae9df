"""Rejections reach the events log at most once per class a second, each event saying how many
it stands for; the counters stay exact (issue 12, item 4)."""

from __future__ import annotations

from gcs.station.rejections import RejectionLimiter, rejection_counters


def test_a_flood_of_rejections_is_one_event_per_class_a_second() -> None:
    limiter = RejectionLimiter(1.0)
    admitted: list[tuple[float, int]] = []
    for i in range(10_000):  # 1 kHz of signing rejections for 10 s, 10 Hz of roaming ones
        now_s = i * 1e-3
        if (left_out := limiter.admit("signing", now_s)) is not None:
            admitted.append((now_s, left_out))
        if i % 100 == 0:  # another class has its own budget: 0 s, 1 s, ... are logged for it too
            assert (limiter.admit("roaming", now_s) is not None) == (i % 1000 == 0)
    assert [round(t, 3) for t, _ in admitted] == [float(k) for k in range(10)]
    assert [n for _, n in admitted] == [0] + [999] * 9
    assert len(admitted) + sum(n for _, n in admitted) + limiter.suppressed["signing"] == 10_000


def test_rejection_counters_by_class() -> None:
    got = rejection_counters({"signing_rejected": 7, "handler_errors": 1},
                             {"roaming_rejected_messages": 3, "unknown_system": 2, "other_component": 9},
                             {"frames": 100, "encoded": 5, "mavlink1": 1, "skipped_bytes": 40, "bad_crc": 4,
                              "unknown_msg": 2})
    assert got == {"signing": 7, "roaming": 3, "malformed": 6, "unknown_source": 2, "flood": 0}
