# Issue 24, stage 2 (fine), per rule.md: only for scenarios where no stage-1 candidate was accepted;
# the knob's midpoint between the two adjacent rungs whose DWA successes lie either side of the
# window, written here before it runs. Same common edits as stage 1.
seeds: {first: 400, trials: 20}
scenarios:
  2:
    # stage 1: L 2.4 m -> DWA 0/20 (below the window 2-6), L 2.0 m -> 8/20 (above): midpoint 2.2 m
    L2.2: {obstacles.1.length: 2.2, obstacles.1.y: [1.25, 1.45], obstacles.1.height: [0.10, 0.15]}
    # stage 2, second (the last the rule allows): L 2.2 m -> DWA 1/20 (below), L 2.0 m -> 8/20
    # (above): midpoint 2.1 m
    L2.1: {obstacles.1.length: 2.1, obstacles.1.y: [1.30, 1.50], obstacles.1.height: [0.10, 0.15]}
