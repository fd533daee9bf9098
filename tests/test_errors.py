"""testbench.errors: a value quoted in a message is cut with its size said; a printed line of a
message is at most 2,000 characters."""

from __future__ import annotations

from testbench.errors import MAX_MESSAGE_CHARS, bounded, shown_value


def test_short_values_are_their_repr():
    for value in ([1, 2.5, "a"], (1,), {"k": [1]}, set(), "text", b"x", 3, None):
        assert shown_value(value) == repr(value)


def test_long_values_are_cut_with_their_size():
    text = shown_value([0.1] * 120_000)
    assert text.startswith("[0.1, 0.1, ") and text.endswith(", ... (120,000 elements)]") and len(text) < 300
    text = shown_value("a" * 3_800_000)
    assert text.startswith("'aaa") and text.endswith("...' (3,800,000 characters)") and len(text) < 300
    assert shown_value({f"k{i}": i for i in range(10_000)}).endswith("... (10,000 keys)}")
    assert shown_value(10**5000) == "an integer of 16,610 bits"  # (its decimal repr raises)


def test_nested_values_are_bounded_and_show_their_start():
    nested: list = [1] * 1000
    for _ in range(40):
        nested = [nested]
    text = shown_value(nested)
    assert text.startswith("[" * 41 + "1, 1") and "(1,000 elements)" in text and len(text) < 400
    text = shown_value([["x" * 1000] * 1000] * 1000)
    assert "(1,000 characters)" in text and text.endswith("... (1,000 elements)]") and len(text) < 600


def test_a_printed_line_is_bounded_and_says_its_length():
    message = "a.yaml:3: name: " + "x" * 3_000_000 + "\nb.yaml:4: short"
    first, second = bounded(message).split("\n")
    assert len(first) == MAX_MESSAGE_CHARS and first.startswith("a.yaml:3: name: xxx")
    assert first.endswith("... (a line of 3,000,016 characters, cut)") and second == "b.yaml:4: short"
