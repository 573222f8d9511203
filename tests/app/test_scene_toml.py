"""The resolved scene is written back as TOML by tomli-w: any string survives the round trip."""
import tomllib

import pytest

from mpsfem.scene import builtin_scenes, load_scene, parse_toml, resolve, to_toml

ODD = [
    "two\nlines",
    'a "quoted" word and a \'single\' one',
    "back\\slash \\n not a newline",
    "unicode: Wasserstoß ✓ λ/l0² — 日本",
    "tab\there, carriage\rreturn, trailing newline\n",
    '"""triple quotes""" and \'\'\'',
]


@pytest.mark.parametrize("text", ODD)
def test_odd_description_round_trips(text):
    sc = load_scene("dam_break", [])
    sc["scene"]["description"] = text
    out = to_toml(sc)
    assert tomllib.loads(out)["scene"]["description"] == text
    back = resolve(parse_toml(out, "round trip"))
    assert back == sc


@pytest.mark.parametrize("name", sorted(builtin_scenes()))
def test_builtin_scenes_round_trip(name):
    sc = load_scene(name, [])
    assert resolve(parse_toml(to_toml(sc), name)) == sc
