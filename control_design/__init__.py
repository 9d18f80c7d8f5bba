"""control_design: digital RS controller design on greybox models.

Planned (see the issues): pole placement with fixed parts H_S and H_R, sensitivity functions and margins, Youla–Kučera
shaping with clarabel, balanced reduction and robustness analysis. Imports greybox only.
"""
