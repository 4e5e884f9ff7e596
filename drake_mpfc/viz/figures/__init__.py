"""The thesis's figures, one module per scenario: drawing only.

Each module draws what its scenario (`drake_mpfc.scenarios`) computed: closed-loop
logs and the data the scenario prepares for a figure. The modules import nothing from
`drake_mpfc.scenarios`, so a scenario's ``run`` and ``figures`` may call them (lazily:
matplotlib is an optional extra); which runs a figure needs is the scenario's business.
"""
