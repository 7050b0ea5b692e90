# Issue 24: the candidates chosen by rule.md (configs/scenarios/scenario<N>_v2.yaml are these;
# tests/sim/test_worlds.py checks that each committed preset resolves to its candidate's config).
1: {file: candidates-1.yaml, candidate: a1.75}
2: {file: candidates-2.yaml, candidate: L2.1}
3: {file: candidates-1.yaml, candidate: f1.8}
4: {file: candidates-1.yaml, candidate: a1.0}
