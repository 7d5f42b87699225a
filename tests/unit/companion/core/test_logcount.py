from companion.core.logcount import worth_logging


def test_first_tenth_hundredth_then_every_nth() -> None:
    assert [n for n in range(1, 3001) if worth_logging(n)] == [1, 10, 100, 1000, 2000, 3000]
    assert [n for n in range(1, 30001) if worth_logging(n, 10000)] == [1, 10, 100, 10000, 20000, 30000]
