"""Words for people: plurals, and failures said in one line."""

from __future__ import annotations

from collective.text import count, failure


def test_a_count_of_one_is_singular_and_any_other_plural():
    assert [count(n, "robot") for n in (0, 1, 2)] == ["0 robots", "1 robot", "2 robots"]


def test_a_failure_says_its_message_or_else_where_it_was_raised():
    def empty_next() -> None:
        next(iter([]))

    try:
        empty_next()
    except StopIteration as err:
        said = failure(err)
    assert said.startswith("StopIteration at test_text.py:") and said.endswith(" in empty_next")
    assert failure(ValueError("trip wire")) == "ValueError: trip wire"
    assert failure(KeyError()) == "KeyError"  # never raised: no traceback to point at
