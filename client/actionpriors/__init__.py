"""Action priors: a client for the prior store, and learners that explore with its priors.

Only numpy-light names are exported here, and each is imported when first used, so a
command line that imports the package starts at once. Import Gymnasium-based parts
explicitly: ``actionpriors.envs`` (registers the env ids) and ``actionpriors.learner``.
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from actionpriors.client import AsyncPriorClient, PriorClient
    from actionpriors.client.contributions import PartialSubmissionError
    from actionpriors.client.domains import ensure_domain
    from actionpriors.client.types import (
        ApiKey,
        Contribution,
        ContributionPage,
        Domain,
        DomainFeatures,
        DomainPage,
        ImportResult,
        LedgerFilter,
        Priors,
        Snapshot,
        StoreInfo,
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
        APIStatusError,
        APITimeoutError,
        AuthenticationError,
        BadRequestError,
        ConflictError,
        DomainMismatchError,
        InternalServerError,
        NotFoundError,
        PayloadTooLargeError,
        PermissionDeniedError,
        PriorStoreError,
        RateLimitError,
        ServiceUnavailableError,
        UnprocessableEntityError,
    )
    from actionpriors.features import FeatureLayout
    from actionpriors.priors import ActionPrior, Coverage, TablePrior, UniformPrior
    from actionpriors.remote import RemotePrior
    from actionpriors.solver import value_iteration

#: Each public name and the module it lives in.
_HOMES = {
    "APIConnectionError": "actionpriors.errors",
    "APIStatusError": "actionpriors.errors",
    "APITimeoutError": "actionpriors.errors",
    "ActionPrior": "actionpriors.priors",
    "ApiKey": "actionpriors.client.types",
    "AsyncPriorClient": "actionpriors.client",
    "AuthenticationError": "actionpriors.errors",
    "BadRequestError": "actionpriors.errors",
    "ConflictError": "actionpriors.errors",
    "Contribution": "actionpriors.client.types",
    "ContributionPage": "actionpriors.client.types",
    "Coverage": "actionpriors.priors",
    "Domain": "actionpriors.client.types",
    "DomainMismatchError": "actionpriors.errors",
    "DomainFeatures": "actionpriors.client.types",
    "DomainPage": "actionpriors.client.types",
    "Encoder": "actionpriors.encoders",
    "FeatureLayout": "actionpriors.features",
    "FunctionEncoder": "actionpriors.encoders",
    "ImportResult": "actionpriors.client.types",
    "InternalServerError": "actionpriors.errors",
    "LedgerFilter": "actionpriors.client.types",
    "NotFoundError": "actionpriors.errors",
    "Occupancy8Encoder": "actionpriors.encoders",
    "PartialSubmissionError": "actionpriors.client.contributions",
    "PayloadTooLargeError": "actionpriors.errors",
    "PermissionDeniedError": "actionpriors.errors",
    "PriorClient": "actionpriors.client",
    "PriorStoreError": "actionpriors.errors",
    "Priors": "actionpriors.client.types",
    "RateLimitError": "actionpriors.errors",
    "RemotePrior": "actionpriors.remote",
    "ServiceUnavailableError": "actionpriors.errors",
    "Snapshot": "actionpriors.client.types",
    "StateEncoder": "actionpriors.encoders",
    "StoreInfo": "actionpriors.client.types",
    "TablePrior": "actionpriors.priors",
    "UniformPrior": "actionpriors.priors",
    "UnprocessableEntityError": "actionpriors.errors",
    "ensure_domain": "actionpriors.client.domains",
    "get_encoder": "actionpriors.encoders",
    "observation_rows": "actionpriors.encoders",
    "register_encoder": "actionpriors.encoders",
    "value_iteration": "actionpriors.solver",
}


def __getattr__(name: str) -> Any:
    """Import a public name's module at its first use (PEP 562)."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'actionpriors' has no attribute {name!r}")
    value = getattr(import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public names too, before their first use: what completion in a REPL offers."""
    return sorted({*globals(), *_HOMES})


__all__ = [
    "APIConnectionError",
    "APIStatusError",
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
    "DomainFeatures",
    "DomainMismatchError",
    "DomainPage",
    "Encoder",
    "FeatureLayout",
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
    "ServiceUnavailableError",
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
