"""The web layer: `app` builds the FastAPI app from `routes`, `dependencies`, `middleware` and
`errors`; `schemas` is the wire contract, `decode` turns the wire formats into pipeline inputs,
`openapi` the committed document."""
