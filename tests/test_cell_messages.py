"""Cell-file messages a user can act on: a misspelt key named first with the key it likely
means, a key without its unit suffix named with the expected key, ranges in the file's units."""

import pytest

from pathcorr.cell.loader import default_cell_path, load_cell
from pathcorr.cell.schema import likely_key, show
from pathcorr.errors import CellError

DEFAULT = default_cell_path().read_text(encoding="utf-8")


def error_of(tmp_path, old: str, new: str) -> str:
    assert old in DEFAULT, old
    path = tmp_path / "c.toml"
    path.write_text(DEFAULT.replace(old, new, 1), encoding="utf-8")
    with pytest.raises(CellError) as info:
        load_cell(path)
    return str(info.value).removeprefix(f"{path}: ")


def test_a_misspelt_required_key_is_named_not_reported_missing(tmp_path):
    message = error_of(tmp_path, "repeatability_mm = 0.04", "repeatibility_mm = 0.04")
    assert message == "robots.meas.accuracy.repeatibility_mm: unknown key; did you mean 'repeatability_mm'?"


def test_a_key_without_its_unit_is_named_with_the_expected_key(tmp_path):
    message = error_of(tmp_path, "noise_mm = 0.02", "noise = 0.02")
    assert message == "sensor.noise: unknown key; did you mean 'noise_mm'? (the unit is part of the key)"


def test_a_misspelt_optional_key_beside_the_right_one_lists_the_valid_keys(tmp_path):
    message = error_of(tmp_path, "repeatability_mm = 0.04",
                       "repeatability_mm = 0.04\nrepeatibility_mm = 0.04")
    assert message == ("robots.meas.accuracy.repeatibility_mm: unknown key; did you mean 'repeatability_mm'? "
                       "valid keys here: absolute_mm, repeatability_mm")


def test_a_range_error_speaks_the_files_units_rounded_and_names_the_limits(tmp_path):
    message = error_of(tmp_path, "to_mm = 1170.0", "to_mm = 1e9")
    assert message.startswith("programs.measure.series[0].to_mm: expected a value from from_mm (")
    assert "mm) to the feature's length (" in message and message.endswith("mm), got 1000000000.0")
    assert "0000000000001" not in message


def test_likely_key_and_show():
    assert likely_key("noise", ["noise_mm", "fov_width_mm"]) == "noise_mm"
    assert likely_key("prefx", ["prefix", "count"]) == "prefix"
    assert likely_key("colour", ["prefix", "count"]) is None
    assert likely_key("count", ["count"]) is None
    assert show(235.00000000000003) == "235.0"
    assert show([0.1 + 0.2, 1.0, "a"]) == "[0.3, 1.0, 'a']"
