"""Dense unsafe stepping penalty (paper Eqs. (4)-(10)) and footstep hazard detection, in torch.

Everything here is a pure function of tensors (foot pose/velocity, terrain samples, command) so
that it is unit-tested on constructed scenes without building an mjlab environment. Shapes:
``B`` environments, ``F`` feet, ``K`` cone rays, ``M`` samples per ray, ``P x Q`` foot patch.

Sign convention: both terms are <= 0 (penalties) and enter the reward with weight +1.0 as in
Table I ("Unsafe stepping", Eq. (10)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from omnistair.recon import sobel
from omnistair.sim.footsteps import SoleRule
from omnistair.tasks.heightfield import HeightField


@dataclass
class UnsafeSteppingCfg:
  """Parameters of the dense unsafe stepping penalty (the paper gives no numbers; ours)."""

  w_colli: float = 1.0
  """w1 of Eq. (10): weight of the foot-collision term r_colli (m/s scale)."""
  w_edge: float = 5.0
  """w2 of Eq. (10): weight of the edge term r_edge (metres scale, hence larger)."""
  d_unsafe: float = 0.25
  """Eq. (5): distance (m, from the sole centre) below which the collision term is active."""
  cone_half_angle: float = math.radians(15.0)
  """Half-angle of the 30 deg search cone around the foot XY velocity (rad)."""
  num_rays: int = 5
  """Rays spanning the cone."""
  ray_step: float = 0.025
  """Spacing (m) of the samples along each ray, out to d_unsafe."""
  obstacle_height: float = 0.02
  """A terrain sample is an obstacle when it rises this far (m) above the foot sole."""
  eps_slope: float = 1.0
  """Eq. (6): slope |grad h| (rise/run) at the obstacle above which it is a riser, not a slope.
  tan(0.4 rad) = 0.42 for the steepest curriculum slope; a riser sampled at 2.5 cm reads >= 2."""
  min_speed: float = 0.05
  """Foot XY speeds (m/s) below this have no direction and give no collision penalty."""
  patch_size: tuple[float, float] = (0.24, 0.24)
  """Extent (m) of the local height map under the foot (x along the base heading, y left)."""
  patch_resolution: float = 0.02
  """Cell size (m) of the local foot height map fed to the Sobel operator."""
  edge_threshold: float = 0.6
  """Sobel gradient magnitude (rise/run) above which a cell is an edge point (> tan(0.4))."""
  d_min: float = 0.10
  """Eq. (8): foot height (m) above the highest terrain under it where the edge term vanishes."""
  min_command: float = 0.1
  """Commanded XY speeds (m/s) below this have no direction and give no edge penalty."""


# ----------------------------------------------------------------------------------------------
# Foot-collision term, Eqs. (4)-(6).


def cone_ray_offsets(vel_xy: torch.Tensor, cfg: UnsafeSteppingCfg) -> torch.Tensor:
  """Sample offsets (m) along K rays inside the cone around each foot velocity; [B, F, 2] -> [B, F, K, M, 2]."""
  speed = torch.linalg.norm(vel_xy, dim=-1, keepdim=True)  # [B, F, 1]
  fallback = torch.zeros_like(vel_xy)
  fallback[..., 0] = 1.0
  direction = torch.where(speed > 1e-9, vel_xy / speed.clamp(min=1e-9), fallback)  # [B, F, 2]
  heading = torch.atan2(direction[..., 1], direction[..., 0])  # [B, F]
  k = cfg.num_rays
  rel = torch.linspace(-cfg.cone_half_angle, cfg.cone_half_angle, k, device=vel_xy.device) if k > 1 \
    else torch.zeros(1, device=vel_xy.device)
  ang = heading.unsqueeze(-1) + rel  # [B, F, K]
  m = max(1, int(math.floor(cfg.d_unsafe / cfg.ray_step + 1e-9)))
  dist = torch.arange(1, m + 1, device=vel_xy.device, dtype=vel_xy.dtype) * cfg.ray_step  # [M]
  dirs = torch.stack([torch.cos(ang), torch.sin(ang)], dim=-1)  # [B, F, K, 2]
  return dirs.unsqueeze(-2) * dist.view(1, 1, 1, -1, 1)  # [B, F, K, M, 2]


def nearest_obstacle(offsets: torch.Tensor, heights: torch.Tensor, foot_z: torch.Tensor,
                     obstacle_height: float) -> tuple[torch.Tensor, torch.Tensor]:
  """Nearest sample rising above the sole: d_xy [B, F, 2] and found [B, F] from offsets [B, F, K, M, 2],
  heights [B, F, K, M]."""
  b, f, k, m, _ = offsets.shape
  is_obs = heights > (foot_z.view(b, f, 1, 1) + obstacle_height)  # [B, F, K, M]
  dist = torch.linalg.norm(offsets, dim=-1)  # [B, F, K, M]
  dist = torch.where(is_obs, dist, torch.full_like(dist, float("inf")))
  flat = dist.view(b, f, k * m)
  best = torch.argmin(flat, dim=-1)  # [B, F]
  found = torch.isfinite(torch.gather(flat, -1, best.unsqueeze(-1)).squeeze(-1))  # [B, F]
  d_xy = torch.gather(offsets.view(b, f, k * m, 2), 2, best.view(b, f, 1, 1).expand(b, f, 1, 2)).squeeze(2)
  return torch.where(found.unsqueeze(-1), d_xy, torch.zeros_like(d_xy)), found


def collision_penalty(vel_xy: torch.Tensor, d_xy: torch.Tensor, found: torch.Tensor, slope: torch.Tensor,
                      cfg: UnsafeSteppingCfg) -> torch.Tensor:
  """r_colli of Eq. (6) per foot (<= 0); [B, F, 2], [B, F, 2], [B, F], [B, F] -> [B, F]."""
  dist = torch.linalg.norm(d_xy, dim=-1).clamp(min=1e-6)  # [B, F]
  p_colli = torch.clamp((vel_xy * d_xy).sum(-1) / dist, min=0.0)  # Eq. (4)
  d_colli = torch.clamp(1.0 - dist / cfg.d_unsafe, min=0.0)  # Eq. (5)
  speed = torch.linalg.norm(vel_xy, dim=-1)
  active = found & (slope > cfg.eps_slope) & (speed >= cfg.min_speed)
  return -active.float() * p_colli * d_colli


def collision_term(hf: HeightField, foot_xy: torch.Tensor, foot_z: torch.Tensor, vel_xy: torch.Tensor,
                   cfg: UnsafeSteppingCfg) -> torch.Tensor:
  """r_colli per foot from the terrain height field; [B, F, 2], [B, F], [B, F, 2] -> [B, F]."""
  offsets = cone_ray_offsets(vel_xy, cfg)  # [B, F, K, M, 2]
  heights = hf.sample(foot_xy.unsqueeze(2).unsqueeze(2) + offsets)  # [B, F, K, M]
  d_xy, found = nearest_obstacle(offsets, heights, foot_z, cfg.obstacle_height)
  slope = hf.slope(foot_xy + d_xy)  # [B, F] slope at the end of d_xy
  return collision_penalty(vel_xy, d_xy, found, slope, cfg)


# ----------------------------------------------------------------------------------------------
# Edge-stepping term, Eqs. (7)-(9).

def patch_offsets(cfg: UnsafeSteppingCfg, device: str | torch.device = "cpu") -> torch.Tensor:
  """Cell-centre offsets (m) of the local foot map in the heading frame, centred on the foot; [P, Q, 2]."""
  p = max(3, int(round(cfg.patch_size[0] / cfg.patch_resolution)))
  q = max(3, int(round(cfg.patch_size[1] / cfg.patch_resolution)))
  xs = (torch.arange(p, device=device, dtype=torch.float32) - (p - 1) / 2) * cfg.patch_resolution
  ys = (torch.arange(q, device=device, dtype=torch.float32) - (q - 1) / 2) * cfg.patch_resolution
  xx, yy = torch.meshgrid(xs, ys, indexing="ij")
  return torch.stack([xx, yy], dim=-1)


def sobel_gradient(patch: torch.Tensor, spacing: float) -> tuple[torch.Tensor, torch.Tensor]:
  """Sobel estimate of (dh/dx, dh/dy) on the interior cells; [..., P, Q] -> 2 x [..., P-2, Q-2]
  (:func:`omnistair.recon.sobel.sobel_interior`, the operator of the reconstruction losses too)."""
  return sobel.sobel_interior(patch, spacing)


def edge_points(gx: torch.Tensor, gy: torch.Tensor, threshold: float) -> torch.Tensor:
  """Edge points e_i of Eq. (7), 0/1: cells whose Sobel magnitude exceeds ``threshold``; 2 x [...] -> [...].

  Squares are compared (:func:`omnistair.recon.sobel.exceeds`), so the mask is the same on every CPU; the
  reference and the fused penalty both use this mask.
  """
  return sobel.exceeds(gx, gy, threshold).float()


def edge_penalty(patch: torch.Tensor, foot_z: torch.Tensor, cmd_xy: torch.Tensor,
                 cfg: UnsafeSteppingCfg) -> torch.Tensor:
  """r_edge of Eq. (9) per foot (<= 0); patch [B, F, P, Q] heights, foot_z [B, F], cmd_xy [B, 2] -> [B, F].

  The patch is centred on the sole centre and laid out like the policy map (i along the base
  heading, j to the left), so the command (base frame) and the patch share axes.
  """
  gx, gy = sobel_gradient(patch, cfg.patch_resolution)  # [B, F, P-2, Q-2]
  edge = edge_points(gx, gy, cfg.edge_threshold)  # [B, F, P-2, Q-2]
  coords = patch_offsets(cfg, patch.device)[1:-1, 1:-1]  # [P-2, Q-2, 2]
  return _edge_from_points(patch, gx, gy, edge, coords, foot_z, cmd_xy, cfg)


def _edge_from_points(patch: torch.Tensor, gx: torch.Tensor, gy: torch.Tensor, edge: torch.Tensor,
                      coords: torch.Tensor, foot_z: torch.Tensor, cmd_xy: torch.Tensor,
                      cfg: UnsafeSteppingCfg) -> torch.Tensor:
  """Eqs. (7)-(9) from the Sobel gradient and the edge points (0/1); [B, F, P-2, Q-2] -> [B, F]."""
  n_edge = edge.sum(dim=(-1, -2))  # [B, F]
  e_c = (edge.unsqueeze(-1) * coords).sum(dim=(-2, -3)) / n_edge.clamp(min=1.0).unsqueeze(-1)  # [B, F, 2]
  g = torch.stack([gx.mean(dim=(-1, -2)), gy.mean(dim=(-1, -2))], dim=-1)  # [B, F, 2] local mean gradient
  cmd_norm = torch.linalg.norm(cmd_xy, dim=-1, keepdim=True)  # [B, 1]
  v_hat = (cmd_xy / cmd_norm.clamp(min=1e-6)).unsqueeze(1)  # [B, 1, 2]
  s_f = -torch.sign((g * v_hat).sum(-1))  # [B, F]
  # Eq. (7) with the sign factor applied inside the min: negative when the edge lies under the
  # front half ascending (or the rear half descending), zero otherwise, as the text specifies.
  p_edge = torch.clamp(s_f * (e_c * v_hat).sum(-1), max=0.0)  # [B, F]
  d_z = (foot_z - patch.amax(dim=(-1, -2))).clamp(min=0.0)  # sole height above the highest support
  d_edge = torch.clamp(1.0 - d_z / cfg.d_min, min=0.0)
  active = (n_edge > 0) & (cmd_norm >= cfg.min_command)
  return torch.where(active, p_edge * d_edge, torch.zeros_like(p_edge))


def foot_patch_points(foot_xy: torch.Tensor, yaw: torch.Tensor, cfg: UnsafeSteppingCfg) -> torch.Tensor:
  """World XY of the foot patch cells, heading-aligned; foot_xy [B, F, 2], yaw [B] -> [B, F, P, Q, 2]."""
  off = patch_offsets(cfg, foot_xy.device)  # [P, Q, 2]
  c, s = torch.cos(yaw).view(-1, 1, 1), torch.sin(yaw).view(-1, 1, 1)
  wx = c * off[..., 0] - s * off[..., 1]  # [B, P, Q]
  wy = s * off[..., 0] + c * off[..., 1]
  return foot_xy.unsqueeze(2).unsqueeze(2) + torch.stack([wx, wy], dim=-1).unsqueeze(1)


def edge_term(hf: HeightField, foot_xy: torch.Tensor, foot_z: torch.Tensor, yaw: torch.Tensor,
              cmd_xy: torch.Tensor, cfg: UnsafeSteppingCfg) -> torch.Tensor:
  """r_edge per foot from the terrain height field; [B, F, 2], [B, F], [B], [B, 2] -> [B, F]."""
  patch = hf.sample(foot_patch_points(foot_xy, yaw, cfg))  # [B, F, P, Q]
  return edge_penalty(patch, foot_z, cmd_xy, cfg)


def unsafe_stepping_penalty(hf: HeightField, foot_xy: torch.Tensor, foot_z: torch.Tensor,
                            foot_vel_xy: torch.Tensor, yaw: torch.Tensor, cmd_xy: torch.Tensor,
                            cfg: UnsafeSteppingCfg) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
  """r_safe of Eq. (10) summed over feet, with the per-foot terms; -> [B], [B, F], [B, F]."""
  r_colli = collision_term(hf, foot_xy, foot_z, foot_vel_xy, cfg)
  r_edge = edge_term(hf, foot_xy, foot_z, yaw, cmd_xy, cfg)
  r_safe = (cfg.w_colli * r_colli + cfg.w_edge * r_edge).sum(-1)
  return r_safe, r_colli, r_edge


class UnsafeSteppingPenalty:
  """``unsafe_stepping_penalty`` with its constants built once and one terrain lookup per stage.

  Same values as the reference functions above (tested equal): the cone directions, sample
  distances, patch offsets and slope neighbours are tensors made at construction; the collision
  samples and the foot patches of all feet are read in one raster lookup, the four slope
  neighbours of all feet in a second; the edge mask is :func:`edge_points`, as in ``edge_penalty``.
  Device-agnostic torch.
  """

  def __init__(self, cfg: UnsafeSteppingCfg, device: str | torch.device = "cpu"):
    self.cfg = cfg
    k = cfg.num_rays
    self.rel = torch.linspace(-cfg.cone_half_angle, cfg.cone_half_angle, k, device=device) if k > 1 \
      else torch.zeros(1, device=device)  # [K]
    m = max(1, int(math.floor(cfg.d_unsafe / cfg.ray_step + 1e-9)))
    self.dist = (torch.arange(1, m + 1, device=device, dtype=torch.float32) * cfg.ray_step).view(1, 1, 1, -1, 1)
    self.num_samples = k * m
    self.fallback = torch.tensor([1.0, 0.0], device=device)  # direction of a foot at rest
    self.patch = patch_offsets(cfg, device)  # [P, Q, 2]
    self.coords = self.patch[1:-1, 1:-1]  # [P-2, Q-2, 2]
    self._slope_off: dict[float, torch.Tensor] = {}

  def _slope_offsets(self, h: float) -> torch.Tensor:
    off = self._slope_off.get(h)
    if off is None:
      off = torch.tensor([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]], device=self.patch.device)
      self._slope_off[h] = off
    return off

  def __call__(self, hf: HeightField, foot_xy: torch.Tensor, foot_z: torch.Tensor, foot_vel_xy: torch.Tensor,
               yaw: torch.Tensor, cmd_xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """r_safe [B] and the per-foot r_colli, r_edge [B, F], as ``unsafe_stepping_penalty``."""
    cfg = self.cfg
    b, f = foot_xy.shape[:2]
    p, q = self.patch.shape[:2]
    # Cone rays around the foot velocity (cone_ray_offsets).
    speed = torch.linalg.norm(foot_vel_xy, dim=-1, keepdim=True)  # [B, F, 1]
    direction = torch.where(speed > 1e-9, foot_vel_xy / speed.clamp(min=1e-9), self.fallback)
    ang = torch.atan2(direction[..., 1], direction[..., 0]).unsqueeze(-1) + self.rel  # [B, F, K]
    dirs = torch.stack([torch.cos(ang), torch.sin(ang)], dim=-1)  # [B, F, K, 2]
    offsets = dirs.unsqueeze(-2) * self.dist  # [B, F, K, M, 2]
    # Heading-aligned patch offsets (foot_patch_points).
    c, s = torch.cos(yaw).view(-1, 1, 1), torch.sin(yaw).view(-1, 1, 1)
    wx = c * self.patch[..., 0] - s * self.patch[..., 1]  # [B, P, Q]
    wy = s * self.patch[..., 0] + c * self.patch[..., 1]
    patch_rel = torch.stack([wx, wy], dim=-1).view(b, 1, p * q, 2).expand(b, f, p * q, 2)
    # One lookup for the collision samples and the patch cells of every foot.
    rel = torch.cat([offsets.view(b, f, self.num_samples, 2), patch_rel], dim=2)  # [B, F, KM + PQ, 2]
    heights = hf.sample(foot_xy.unsqueeze(2) + rel)  # [B, F, KM + PQ]
    k, m = offsets.shape[2:4]
    d_xy, found = nearest_obstacle(offsets, heights[..., :self.num_samples].view(b, f, k, m), foot_z,
                                   cfg.obstacle_height)
    # Slope at the end of d_xy: the four neighbours in one lookup (HeightField.slope).
    h = hf.resolution
    nb = hf.sample((foot_xy + d_xy).unsqueeze(-2) + self._slope_offsets(h))  # [B, F, 4]
    r_colli = collision_penalty(foot_vel_xy, d_xy, found, HeightField.slope_from_neighbours(nb, h), cfg)
    # Edge term (edge_penalty) on the patch heights.
    patch = heights[..., self.num_samples:].view(b, f, p, q)
    gx, gy = sobel_gradient(patch, cfg.patch_resolution)
    edge = edge_points(gx, gy, cfg.edge_threshold)  # [B, F, P-2, Q-2]
    r_edge = _edge_from_points(patch, gx, gy, edge, self.coords, foot_z, cmd_xy, cfg)
    r_safe = (cfg.w_colli * r_colli + cfg.w_edge * r_edge).sum(-1)
    return r_safe, r_colli, r_edge


# ----------------------------------------------------------------------------------------------
# Hazard detection for the safe stepping rate (Sec. IV-B-1).


SoleCfg = SoleRule
"""The sole and hazard thresholds of the safe stepping rate (one definition, in sim.footsteps)."""


def sole_points(site_pos: torch.Tensor, site_yaw: torch.Tensor, cfg: SoleCfg) -> torch.Tensor:
  """World XY of sole sample points; site_pos [B, F, 3], site_yaw [B, F] -> [B, F, S, 2]."""
  xs = torch.linspace(-cfg.half_length, cfg.half_length, cfg.nx, device=site_pos.device)
  ys = torch.linspace(-cfg.half_width, cfg.half_width, cfg.ny, device=site_pos.device)
  xx, yy = torch.meshgrid(xs, ys, indexing="ij")
  lx, ly = xx.reshape(-1), yy.reshape(-1)  # [S]
  c, s = torch.cos(site_yaw).unsqueeze(-1), torch.sin(site_yaw).unsqueeze(-1)  # [B, F, 1]
  wx = site_pos[..., 0:1] + c * lx - s * ly
  wy = site_pos[..., 1:2] + s * lx + c * ly
  return torch.stack([wx, wy], dim=-1)


def unsupported_fraction(sole_z: torch.Tensor, terrain_z: torch.Tensor, tol: float) -> torch.Tensor:
  """Fraction of sole points with no terrain within ``tol`` below; sole_z [B, F], terrain_z [B, F, S] -> [B, F]."""
  return (terrain_z < sole_z.unsqueeze(-1) - tol).float().mean(-1)


def riser_contact(normal: torch.Tensor, found: torch.Tensor, max_normal_z: float) -> torch.Tensor:
  """Whether any contact slot touches a steep face; normal [B, F, N, 3], found [B, F, N] -> [B, F]."""
  steep = normal[..., 2].abs() < max_normal_z
  return (steep & (found > 0)).any(-1)


class FootstepHazardCounter:
  """Counts footsteps and hazardous ones per env and foot (vectorized).

  A footstep is one touchdown. It is hazardous when the foot touched a riser (a steep face)
  during the swing that ended with this touchdown or at the touchdown itself, or when more than
  ``unsupported_limit`` of the sole is unsupported at touchdown (edge landing).
  """

  def __init__(self, num_envs: int, num_feet: int, device: str | torch.device, cfg: SoleCfg = SoleCfg()):
    self.cfg = cfg
    z = lambda: torch.zeros(num_envs, num_feet, device=device)  # noqa: E731
    self.swing_riser = torch.zeros(num_envs, num_feet, dtype=torch.bool, device=device)
    self.steps, self.hazards, self.riser, self.edge = z(), z(), z(), z()

  def update(self, first_contact: torch.Tensor, riser_now: torch.Tensor, unsupported: torch.Tensor,
             active: torch.Tensor | None = None) -> None:
    """One control step; all [B, F] (bool, bool, fraction); ``active`` [B] masks finished envs."""
    self.swing_riser |= riser_now
    td = first_contact.bool()
    if active is not None:
      td = td & active.unsqueeze(-1)
    edge = td & (unsupported > self.cfg.unsupported_limit)
    colli = td & self.swing_riser
    self.steps += td.float()
    self.riser += colli.float()
    self.edge += edge.float()
    self.hazards += (colli | edge).float()
    self.swing_riser = torch.where(td, torch.zeros_like(self.swing_riser), self.swing_riser)
