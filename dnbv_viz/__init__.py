"""DNBV Studio viewer (Viser app). Draws planner objects and wires GUI to planner calls; no algorithm lives here."""
