"""sim stage (see DESIGN.md data flow)."""
