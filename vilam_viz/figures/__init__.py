"""figures stage (see DESIGN.md data flow)."""
