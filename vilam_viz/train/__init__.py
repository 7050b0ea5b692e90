"""train stage (see DESIGN.md data flow)."""
