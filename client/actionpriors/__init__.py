"""Action priors: a client for the prior store, and learners that explore with its priors.

Only numpy-light names are exported here. Import Gymnasium-based parts explicitly:
``actionpriors.envs`` (registers the env ids) and ``actionpriors.learner``.
"""

from actionpriors.client import (
    ApiKey,
    AsyncPriorClient,
    Contribution,
    ContributionPage,
    Domain,
    DomainPage,
    ImportResult,
    LedgerFilter,
    PriorClient,
    Priors,
    Snapshot,
    StoreInfo,
    ensure_domain,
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
    DomainMismatchError,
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
    "ApiKey",
    "AsyncPriorClient",
    "AuthenticationError",
    "BadRequestError",
    "ConflictError",
    "Contribution",
    "ContributionPage",
    "Coverage",
    "Domain",
    "DomainMismatchError",
    "DomainPage",
    "Encoder",
    "FunctionEncoder",
    "ImportResult",
    "InternalServerError",
    "LedgerFilter",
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
    "StoreInfo",
    "TablePrior",
    "UniformPrior",
    "UnprocessableEntityError",
    "ensure_domain",
    "get_encoder",
    "observation_rows",
    "register_encoder",
    "value_iteration",
]
