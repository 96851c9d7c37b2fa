"""The certificate layer: LMI and its exact proof, tightened sets, terminal sets, bounds.

Each stage is a pure function ``stage(design, model, ...) -> (result, [Check])``.
"""

__all__: list[str] = []  # the layer's modules are imported by name
