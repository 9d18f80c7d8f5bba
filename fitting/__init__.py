"""fitting: estimation on greybox models.

Planned (see the issues): closed-loop output-error parameter adaptation (GM-2, IGM-1, IGM-2, RLS-2, MIMO) and S-curve
fitting with IPOPT. Imports greybox only.
"""
