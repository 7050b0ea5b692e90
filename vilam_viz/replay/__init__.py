"""replay stage (see DESIGN.md data flow)."""
