seeds: {first: 600, trials: 10}
scenarios:
  2:
    base: {}
    len20: {obstacles.1.length: 2.0, obstacles.1.y: [1.35, 1.55]}
  3:
    base: {}
  4:
    base: {}
    shy10: {crowd.a_robot: 1.0}
