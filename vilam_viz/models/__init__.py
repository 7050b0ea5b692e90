"""models stage (see DESIGN.md data flow)."""
