# Flat ground and nothing else: where a blind policy (the shipped unitree_rl_lab example) walks.
name: flat
features: []
