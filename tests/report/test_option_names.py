"""The report names every background and data option a job can have run with (a job whose config records
only ``_target_`` must still land in its row)."""

from pathlib import Path

import pytest
import yaml

from selfmodel.report.gather import OPTION_OF_CLASS

CONF = Path(__file__).resolve().parents[2] / "conf"


@pytest.mark.parametrize("group", ["background", "data", "noise", "segment"])
def test_every_option_of_the_group_has_its_name_in_the_report(group):
    for option in sorted((CONF / group).glob("*.yaml")):
        target = (yaml.safe_load(option.read_text()) or {}).get("_target_")
        if target is None:
            continue
        assert OPTION_OF_CLASS[group].get(target.rsplit(".", 1)[-1]) == option.stem, f"{group}/{option.name}"
