"""`PriorClient` and `AsyncPriorClient` are twins: the same public methods, each with the same
parameters (names, kinds, defaults, annotations), the same return type (an iterator's async
form for an iterator) and the same docstring."""

import inspect

import pytest

from actionpriors.client import AsyncPriorClient, PriorClient


def public_methods(cls: type) -> dict[str, object]:
    return {name: member for name, member in inspect.getmembers(cls, callable) if not name.startswith("_")}


def test_both_clients_have_the_same_public_methods() -> None:
    assert sorted(public_methods(PriorClient)) == sorted(public_methods(AsyncPriorClient))


@pytest.mark.parametrize("name", sorted(public_methods(PriorClient)))
def test_each_method_and_its_async_twin_have_one_signature_and_docstring(name: str) -> None:
    sync, twin = getattr(PriorClient, name), getattr(AsyncPriorClient, name)
    assert inspect.iscoroutinefunction(twin) or inspect.isasyncgenfunction(twin), f"{name} is not async"
    sync_signature, twin_signature = inspect.signature(sync), inspect.signature(twin)
    assert list(sync_signature.parameters.values()) == list(twin_signature.parameters.values()), name
    returns = str(sync_signature.return_annotation)
    async_returns = (
        returns.replace("Iterator[", "AsyncIterator[", 1) if returns.startswith("Iterator[") else returns
    )
    assert str(twin_signature.return_annotation) == async_returns, name
    assert inspect.getdoc(sync), f"{name} has no docstring"
    assert inspect.getdoc(sync) == inspect.getdoc(twin), name


def test_the_constructors_differ_only_in_the_transport_and_how_they_sleep() -> None:
    sync = inspect.signature(PriorClient.__init__).parameters
    twin = inspect.signature(AsyncPriorClient.__init__).parameters
    assert list(sync) == list(twin)
    differ = [name for name in sync if sync[name] != twin[name]]
    assert differ == ["http_client", "sleep"]
