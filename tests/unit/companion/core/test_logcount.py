from companion.core.logcount import worth_logging


def test_first_tenth_hundredth_then_every_nth() -> None:
    assert [n for n in range(1, 3001) if worth_logging(n)] == [1, 10, 100, 1000, 2000, 3000]
    assert [n for n in range(1, 30001) if worth_logging(n, 10000)] == [1, 10, 100, 10000, 20000, 30000]


def test_throttle_passes_the_first_event_of_a_kind_then_one_per_interval() -> None:
    from companion.core.logcount import LogThrottle

    now = [0.0]
    throttle = LogThrottle(1.0, clock=lambda: now[0])
    seen = []
    for t in (0.0, 0.5, 0.99, 1.0, 1.5, 2.2):
        now[0] = t
        seen.append((throttle.ready("a"), throttle.ready("b") if t == 0.5 else None))
    assert [a for a, _ in seen] == [True, False, False, True, False, True]
    assert seen[1][1] is True  # another kind has its own interval
