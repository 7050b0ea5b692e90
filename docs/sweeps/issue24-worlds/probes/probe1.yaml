seeds: {first: 600, trials: 10}
scenarios:
  1:
    base: {}
    trig3: {people.0.trigger_x: [2.0, 4.0], people.0.start_delay_s: 0.0}
    trig3fast: {people.0.trigger_x: [2.0, 4.0], people.0.start_delay_s: 0.0, people.0.speed: [1.3, 1.6]}
    trig3shy: {people.0.trigger_x: [2.0, 4.0], people.0.start_delay_s: 0.0, crowd.a_robot: 0.5}
