"""The one check of a parsed mapping's fields (ram_drake/fields.py)."""

import pytest

from ram_drake.fields import check_fields


class SpecError(ValueError):
    pass


def test_a_mapping_with_its_required_fields_passes():
    check_fields({"name": "drawer", "kind": "open"}, ["name"], ["kind"], "spec.yaml", SpecError)
    check_fields({"name": "drawer"}, ["name"], ["kind"], "spec.yaml", SpecError)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ([1, 2], r"spec.yaml: expected a mapping of the fields \['kind', 'name'\], got list"),
        ({"kind": "open"}, r"spec.yaml: missing field\(s\) \['name'\]; the fields are \['kind', 'name'\]"),
        ({"name": "x", "colour": "red"}, r"spec.yaml: unknown field\(s\) \['colour'\];"),
        ({"colour": "red"}, r"missing field\(s\) \['name'\], unknown field\(s\) \['colour'\]"),
    ],
)
def test_what_is_wrong_is_named_with_the_callers_error(data, message):
    with pytest.raises(SpecError, match=message):
        check_fields(data, ["name"], ["kind"], "spec.yaml", SpecError)
