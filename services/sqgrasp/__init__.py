"""SuperQ-GRASP as a service.

``sqgrasp.core`` is the pure geometry core (numpy/scipy/trimesh/fcl, no grpc or fastapi);
the service layers (store, jobs, gRPC, REST, robot client, evaluation) sit on top of it.
"""

__version__ = "0.1.0"
