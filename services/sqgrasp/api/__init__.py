"""The wire layer: gRPC servicers, the REST app and ``sqgrasp serve`` over the Engine.

Every proto <-> domain conversion lives in :mod:`sqgrasp.api.convert`; every error -> status
mapping in :mod:`sqgrasp.api.errors`. Nothing here does geometry: it calls the Engine.
"""

SERVICES = ("decomposition", "grasp", "model")

__all__ = ["SERVICES"]
