"""viz stage (see DESIGN.md data flow)."""
