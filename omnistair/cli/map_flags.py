"""The rolling map's cell statistic, floating-surface step and terrain band as flags (`omnistair replay`,
`omnistair demo`): one parser and one JSON echo for both commands.

The flag defaults repeat :class:`~omnistair.perception.rolling_map.RollingMapCfg`'s (a test checks that they
agree) so that importing a CLI module does not import the rolling map (numba).
"""

from __future__ import annotations

import dataclasses
import math

from omnistair.errors import UsageError

CELL_STATISTIC_CHOICES = ("top", "level", "median", "max")
DEFAULT_CELL_STATISTIC = "top"
DEFAULT_MAX_RISE = "0.3"
DEFAULT_MAX_RISE_SLOPE = 0.9
DEFAULT_FLOATING_STEP = "0.3"


def parse_metres_or_none(text: str, flag: str, none_means: str, positive: bool = False) -> float | None:
  """A flag's value: a finite height in m (>= 0, or > 0 if ``positive``), or 'none'; UsageError otherwise."""
  if text.strip().lower() == "none":
    return None
  try:
    v = float(text)
  except ValueError:
    v = math.nan
  if not (math.isfinite(v) and (v > 0.0 if positive else v >= 0.0)):
    raise UsageError(f"{flag} must be a height {'>' if positive else '>='} 0 in m, or none ({none_means}), "
                     f"got {text!r}")
  return v


def parse_max_rise(text: str) -> float | None:
  """``--max-rise``: a height >= 0 in m, or 'none' (no terrain band); UsageError otherwise."""
  return parse_metres_or_none(text, "--max-rise", "no terrain band")


@dataclasses.dataclass(frozen=True)
class MapFlags:
  """The checked values of --cell-statistic, --max-rise, --max-rise-slope and --floating-step."""

  cell_statistic: str
  max_rise: float | None
  max_rise_slope: float
  floating_step: float | None = 0.3

  @classmethod
  def parse(cls, cell_statistic: str, max_rise: str, max_rise_slope: float,
            floating_step: str = DEFAULT_FLOATING_STEP) -> MapFlags:
    """The flags' values, or UsageError naming the flag with a bad value."""
    if cell_statistic not in CELL_STATISTIC_CHOICES:
      raise UsageError(f"--cell-statistic must be one of {', '.join(CELL_STATISTIC_CHOICES)}, "
                       f"got {cell_statistic!r}")
    rise = parse_max_rise(max_rise)
    if not (math.isfinite(max_rise_slope) and max_rise_slope >= 0.0):
      raise UsageError(f"--max-rise-slope must be a finite rise per metre >= 0, got {max_rise_slope}")
    step = parse_metres_or_none(floating_step, "--floating-step", "floating surfaces kept", positive=True)
    return cls(cell_statistic, rise, float(max_rise_slope), step)

  def apply(self, cfg, base_height: float | None = None):
    """``cfg`` (a RollingMapCfg) with this statistic and terrain band (and ``base_height``, the band's
    base-to-soles height, when given)."""
    extra = {} if base_height is None else {"base_height": float(base_height)}
    return dataclasses.replace(cfg, cell_statistic=self.cell_statistic, max_rise=self.max_rise,
                               max_rise_slope=self.max_rise_slope, floating_step=self.floating_step, **extra)


def map_cfg_doc(cfg) -> dict:
  """The statistic, floating-surface step and terrain band a RollingMapCfg uses, for a command's JSON."""
  return {"cell_statistic": cfg.cell_statistic, "floating_step": cfg.floating_step,
          "terrain_band": {"max_rise": cfg.max_rise, "max_rise_slope": cfg.max_rise_slope,
                           "base_height": cfg.base_height}}
