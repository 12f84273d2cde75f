"""Outside text on the terminal (`dfm2._text`): printed as written, never as rich
markup, never with raw control characters."""

from __future__ import annotations

from rich.console import Console

from dfm2._text import printable, shown

HOSTILE = "fan [/bold] \x1b[31mred\u200e\x07"


def test_control_characters_are_escaped_and_markup_is_not_read() -> None:
    assert printable(HOSTILE) == "fan [/bold] \\x1b[31mred\\u200e\\x07"
    assert printable("two\nlines\tand tab") == "two\nlines\tand tab"
    console = Console(record=True, width=200, color_system=None)
    console.print(f"[bold]name[/bold]: {shown(HOSTILE)}")  # would raise MarkupError raw
    text = console.export_text()
    assert "name: fan [/bold] \\x1b[31mred" in text and "\x1b" not in text


def test_the_demo_timeline_prints_hostile_labels_as_written() -> None:
    from dfm2.eval.warehouse.demo import print_timeline

    encounter = {"label": HOSTILE, "position_m": [1, 2, 1.5], "closest_m": 1.0, "peak_nu": 0.4}
    report = {
        "encounters": [encounter],
        "outcome": "goal",
        "duration_s": 20.0,
        "path_length_m": 30.0,
        "cum_disturbance_m": 0.2,
        "second_to_first_ratio": None,
    }
    event = {
        "index": 0,
        "onset_s": 1.0,
        "offset_s": 2.0,
        "peak_nu": 0.4,
        "narration": HOSTILE,
        "attribution": {"causes": [{"description": HOSTILE, "confidence": 0.9}]},
    }
    seen = {"entry_id": "e1", "first_seen_s": 3.0, "centroid_m": [1.0, 2.0, 1.0]}
    summary = {
        "theta_m": 0.05,
        "events": [event],
        "library": [{"entry_id": "e1", "description": HOSTILE}],
        "reidentified": {"instances": [seen]},
    }
    console = Console(record=True, width=300, color_system=None)
    print_timeline(console, report, summary)
    text = console.export_text()
    assert text.count("fan [/bold] \\x1b[31mred") == 4 and "\x1b" not in text
