"""The thesis's examples: its systems, paths and numbers, one module per example.

- `double_integrator`: Example 3.1 (output trackability).
- `cstr`: the CSTR of Section 3.5.5 (reference, weights, Riccati design).
- `ship`: the ship of Example 4.1 and Section 4.3.2 (path (4.48), closed-form path following).
- `robot`: the two-link robot of Example 4.2 and Section 5.2.2 (path (5.23), terminal region).
- `van_de_vusse`: the Van de Vusse reactor of Section 4.4.2 (paths P1, P2, flat system).
- `car`: the kinematic car of Example 4.3 and Section 5.1.4 (path (5.14), weights, penalties).

Built on the generic methods of `drake_mpfc.design`; only scenarios, tests, benchmarks and
examples import this package.
"""
