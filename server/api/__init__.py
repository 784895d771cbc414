"""The HTTP surface the routers share: request and response schemas, tokens, limits, metrics."""
