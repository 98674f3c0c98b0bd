"""Dynamics models behind one seam (``pets.models.base``): fit on transitions, then give the
planner a view that steps batches of states under batches of actions."""
