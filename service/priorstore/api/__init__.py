"""The HTTP edge, the only layer that knows HTTP: the v1 routes (thin handlers over the core),
the ASGI layers in front of them (limits, the access log, slow clients), request parsing into
numpy, the request and response schemas, auth, and the bytes of answers."""
