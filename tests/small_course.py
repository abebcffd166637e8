"""A terrain spec small enough for the demo's end-to-end tests."""

SMALL_COURSE = """name: two_steps
features:
  - type: stairs
    origin: [1.0, 0.0]
    yaw: 0.0
    width: 1.2
    treads: [0.3, 0.5]
    risers: [0.15, 0.15]
"""
"""A flight of two steps: the demo walks its forward-up route (about 2.4 s simulated)."""
