"""vlm stage (see DESIGN.md data flow)."""
