"""VLM stage: frontiers, prompts, the VLM client and annotation cache, the oracles standing in for
a VLM, and the A_vlm map they give (see docs/architecture.md)."""
