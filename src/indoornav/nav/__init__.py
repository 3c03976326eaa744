"""Navigation: the one expert, online mapping, recurrent policies, sequence training.

- :mod:`indoornav.nav.expert`: the expert (pose, goal, world) -> action that makes the
  demonstrations, relabels DAgger's states and plays the expert row of the evaluation;
- :mod:`indoornav.nav.mapping`: the egocentric occupancy / explored / goal map a robot builds
  online from depth and pose, a grid planner on it, and the classical mapping agent;
- :mod:`indoornav.nav.models`: recurrent policy networks (``cnn_gru`` over depth, ``map_gru``
  over the egocentric map at two scales);
- :mod:`indoornav.nav.sequences`: episodes as sequences, truncated back-propagation through
  time, soft (tied) expert targets.
"""
