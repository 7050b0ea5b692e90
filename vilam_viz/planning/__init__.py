"""planning stage (see DESIGN.md data flow)."""
