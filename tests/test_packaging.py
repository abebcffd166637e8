"""pyproject.toml: the license in the form setuptools accepts without a deprecation banner."""

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_license_is_an_spdx_string_and_the_build_needs_a_setuptools_that_reads_it():
  doc = tomllib.loads((ROOT / "pyproject.toml").read_text())
  # The table form {text = ...} makes setuptools >= 77 print a deprecation banner on every build step.
  assert doc["project"]["license"] == "Apache-2.0"
  (req,) = [r for r in doc["build-system"]["requires"] if r.startswith("setuptools")]
  assert tuple(int(x) for x in re.fullmatch(r"setuptools>=(\d+)(?:\.(\d+))?.*", req).groups(default="0")) >= (77, 0)
  for f in doc["project"].get("license-files", []):
    assert list(ROOT.glob(f)), f"license-files names {f}, which matches no file"
