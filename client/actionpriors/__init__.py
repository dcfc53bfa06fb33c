"""Action priors: a client for the prior store, and learners that explore with its priors.

Only numpy-light names are exported here. Import Gymnasium-based parts explicitly:
``actionpriors.envs`` (registers the env ids) and ``actionpriors.learner``.
"""

from actionpriors.client import (
    AsyncPriorClient,
    Contribution,
    ContributionPage,
    Domain,
    PriorClient,
    Priors,
    Snapshot,
)
from actionpriors.encoders import (
    Encoder,
    FunctionEncoder,
    Occupancy8Encoder,
    StateEncoder,
    get_encoder,
    observation_rows,
    register_encoder,
)
from actionpriors.errors import (
    APIConnectionError,
    APITimeoutError,
    AuthenticationError,
    BadRequestError,
    ConflictError,
    InternalServerError,
    NotFoundError,
    PartialSubmissionError,
    PayloadTooLargeError,
    PermissionDeniedError,
    PriorStoreError,
    RateLimitError,
    UnprocessableEntityError,
)
from actionpriors.priors import ActionPrior, Coverage, TablePrior, UniformPrior
from actionpriors.remote import RemotePrior
from actionpriors.solver import value_iteration

__all__ = [
    "APIConnectionError",
    "APITimeoutError",
    "ActionPrior",
    "AsyncPriorClient",
    "AuthenticationError",
    "BadRequestError",
    "ConflictError",
    "Contribution",
    "ContributionPage",
    "Coverage",
    "Domain",
    "Encoder",
    "FunctionEncoder",
    "InternalServerError",
    "NotFoundError",
    "Occupancy8Encoder",
    "PartialSubmissionError",
    "PayloadTooLargeError",
    "PermissionDeniedError",
    "PriorClient",
    "PriorStoreError",
    "Priors",
    "RateLimitError",
    "RemotePrior",
    "Snapshot",
    "StateEncoder",
    "TablePrior",
    "UniformPrior",
    "UnprocessableEntityError",
    "get_encoder",
    "observation_rows",
    "register_encoder",
    "value_iteration",
]
