"""Domains: create (or reuse), list, get and delete; each request builder beside its twins."""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterable, Iterator, Sequence
from typing import Any

import numpy as np

from actionpriors.client import wire
from actionpriors.client.transport import AsyncAPI, Call, SyncAPI, write_headers
from actionpriors.client.types import Domain, DomainPage, TiePolicy
from actionpriors.errors import ConflictError, DomainMismatchError, NotFoundError, PermissionDeniedError
from actionpriors.features import FeatureLayout
from actionpriors.priors import pseudocount_of


def create_domain_call(
    name: str,
    actions: Sequence[str],
    pseudocount: float | Sequence[float] | None,
    tie_policy: str,
    description: str,
    encoder: str | None = None,
    pseudocount_total: float | None = None,
    half_life: float | None = None,
    features: FeatureLayout | None = None,
) -> Call[Domain]:
    body: dict[str, Any] = {
        "name": name,
        "actions": list(actions),
        "tie_policy": tie_policy,
        "description": description,
    }
    if pseudocount is not None:
        values = np.asarray(pseudocount, dtype=np.float64)
        body["pseudocount"] = float(values) if values.ndim == 0 else values.tolist()
    if pseudocount_total is not None:
        body["pseudocount_total"] = float(pseudocount_total)
    if encoder is not None:
        body["encoder"] = encoder
    body.update(wire.half_life_wire(half_life))  # NaN as text, which the store refuses
    if features is not None:
        body["features"] = features.to_wire()
    return Call(
        "POST", "/v1/domains", wire.parse_domain_response, None, wire.json_bytes(body), write_headers()
    )


def list_domains_call(after: str | None, limit: int) -> Call[DomainPage]:
    params: dict[str, Any] = {"limit": limit}
    if after is not None:
        params["after"] = after
    return Call("GET", "/v1/domains", wire.parse_domain_page, params)


def get_domain_call(name: str) -> Call[Domain]:
    return Call("GET", f"/v1/domains/{name}", wire.parse_domain_response)


def delete_domain_call(name: str) -> Call[None]:
    return Call("DELETE", f"/v1/domains/{name}", lambda r: None, missing_ok_on_retry=True)


def check_same_domain(
    domain: Domain,
    actions: Sequence[str],
    encoder: str | None = None,
    pseudocount: float | Sequence[float] | None = None,
    pseudocount_total: float | None = None,
    half_life: float | None = None,
    features: FeatureLayout | None = None,
) -> Domain:
    """`ensure_domain` reuses an existing domain only when its actions are the ones asked for,
    and its encoder, pseudocount, half-life and feature layout too when they are given."""
    asked_pseudocount = None
    if pseudocount is not None or pseudocount_total is not None:
        asked_pseudocount = np.broadcast_to(
            pseudocount_of(pseudocount, pseudocount_total, len(actions)), (len(actions),)
        ).tolist()
    for what, existing, asked in (
        ("actions", domain.actions, list(actions)),
        ("encoder", domain.encoder, encoder),
        ("pseudocount", domain.pseudocount, asked_pseudocount),
        ("half_life", domain.half_life, None if half_life is None else float(half_life)),
        ("features", domain.features, features),
    ):
        if asked is None or existing == asked or (what == "pseudocount" and _close(existing, asked)):
            continue
        raise DomainMismatchError(
            f"domain {domain.name!r} exists with {what} {existing!r}, not {asked!r}",
            status=409,
            type="domain_mismatch",
            details={"domain": domain.name, "existing": existing, "asked": asked},
        )
    return domain


def _close(a: Any, b: Any) -> bool:
    return len(a) == len(b) and bool(np.allclose(a, b, rtol=1e-9, atol=0))


class Domains(SyncAPI):
    def create_domain(
        self,
        name: str,
        actions: Sequence[str],
        pseudocount: float | Sequence[float] | None = None,
        tie_policy: TiePolicy = "split",
        description: str = "",
        *,
        encoder: str | None = None,
        pseudocount_total: float | None = None,
        half_life: float | None = None,
        features: FeatureLayout | None = None,
    ) -> Domain:
        """``encoder``: the name of the encoder the observation keys come from. Give
        ``pseudocount`` (alpha0 per action) or ``pseudocount_total`` (spread over the
        actions; neither: the store's default, a total of 1): see `actionpriors.priors`.
        ``half_life``: in versions, the decay of the domain's prior reads (none by default).
        ``features``: the layout of the encoder's structured keys (``encoder.features``), which
        `features` ranks and back-off uses."""
        return self._send(
            create_domain_call(
                name,
                actions,
                pseudocount,
                tie_policy,
                description,
                encoder,
                pseudocount_total,
                half_life,
                features,
            )
        )

    def ensure_domain(
        self,
        name: str,
        actions: Sequence[str],
        pseudocount: float | Sequence[float] | None = None,
        tie_policy: TiePolicy = "split",
        description: str = "",
        *,
        encoder: str | None = None,
        pseudocount_total: float | None = None,
        half_life: float | None = None,
        features: FeatureLayout | None = None,
    ) -> Domain:
        """Create the domain, or return the existing one when its actions (and the encoder,
        pseudocount and half-life, if given) match, so a script can run twice; a mismatch raises
        DomainMismatchError (a ConflictError). A key that may not create domains (a writer's, a reader's) gets
        the existing one too; the 403 stands only when there is none."""
        call = create_domain_call(
            name,
            actions,
            pseudocount,
            tie_policy,
            description,
            encoder,
            pseudocount_total,
            half_life,
            features,
        )
        try:
            return self._send(call)
        except ConflictError:
            return check_same_domain(
                self.get_domain(name), actions, encoder, pseudocount, pseudocount_total, half_life, features
            )
        except PermissionDeniedError as denied:
            try:
                existing = self.get_domain(name)
            except NotFoundError:
                raise denied from None
            return check_same_domain(
                existing, actions, encoder, pseudocount, pseudocount_total, half_life, features
            )

    def list_domains(self, *, page_size: int = 1000) -> list[Domain]:
        """Every domain by name, fetched a page at a time."""
        return list(self.iter_domains(page_size=page_size))

    def iter_domains(self, *, page_size: int = 1000) -> Iterator[Domain]:
        """Every domain by name, a page fetched whenever the last one is used up."""
        after = None
        while True:
            page = self._send(list_domains_call(after, page_size))
            yield from page.domains
            if page.next_after is None:
                return
            after = page.next_after

    def get_domain(self, name: str) -> Domain:
        """One domain's settings and counts."""
        return self._send(get_domain_call(name))

    def delete_domain(self, name: str) -> None:
        """Delete a domain with its counts and ledger (the server may require an admin key)."""
        self._send(delete_domain_call(name))


class AsyncDomains(AsyncAPI):
    async def create_domain(
        self,
        name: str,
        actions: Sequence[str],
        pseudocount: float | Sequence[float] | None = None,
        tie_policy: TiePolicy = "split",
        description: str = "",
        *,
        encoder: str | None = None,
        pseudocount_total: float | None = None,
        half_life: float | None = None,
        features: FeatureLayout | None = None,
    ) -> Domain:
        """``encoder``: the name of the encoder the observation keys come from. Give
        ``pseudocount`` (alpha0 per action) or ``pseudocount_total`` (spread over the
        actions; neither: the store's default, a total of 1): see `actionpriors.priors`.
        ``half_life``: in versions, the decay of the domain's prior reads (none by default).
        ``features``: the layout of the encoder's structured keys (``encoder.features``), which
        `features` ranks and back-off uses."""
        return await self._send(
            create_domain_call(
                name,
                actions,
                pseudocount,
                tie_policy,
                description,
                encoder,
                pseudocount_total,
                half_life,
                features,
            )
        )

    async def ensure_domain(
        self,
        name: str,
        actions: Sequence[str],
        pseudocount: float | Sequence[float] | None = None,
        tie_policy: TiePolicy = "split",
        description: str = "",
        *,
        encoder: str | None = None,
        pseudocount_total: float | None = None,
        half_life: float | None = None,
        features: FeatureLayout | None = None,
    ) -> Domain:
        """Create the domain, or return the existing one when its actions (and the encoder,
        pseudocount and half-life, if given) match, so a script can run twice; a mismatch raises
        DomainMismatchError (a ConflictError). A key that may not create domains (a writer's, a reader's) gets
        the existing one too; the 403 stands only when there is none."""
        call = create_domain_call(
            name,
            actions,
            pseudocount,
            tie_policy,
            description,
            encoder,
            pseudocount_total,
            half_life,
            features,
        )
        try:
            return await self._send(call)
        except ConflictError:
            return check_same_domain(
                await self.get_domain(name),
                actions,
                encoder,
                pseudocount,
                pseudocount_total,
                half_life,
                features,
            )
        except PermissionDeniedError as denied:
            try:
                existing = await self.get_domain(name)
            except NotFoundError:
                raise denied from None
            return check_same_domain(
                existing, actions, encoder, pseudocount, pseudocount_total, half_life, features
            )

    async def list_domains(self, *, page_size: int = 1000) -> list[Domain]:
        """Every domain by name, fetched a page at a time."""
        return [domain async for domain in self.iter_domains(page_size=page_size)]

    async def iter_domains(self, *, page_size: int = 1000) -> AsyncIterator[Domain]:
        """Every domain by name, a page fetched whenever the last one is used up."""
        after = None
        while True:
            page = await self._send(list_domains_call(after, page_size))
            for domain in page.domains:
                yield domain
            if page.next_after is None:
                return
            after = page.next_after

    async def get_domain(self, name: str) -> Domain:
        """One domain's settings and counts."""
        return await self._send(get_domain_call(name))

    async def delete_domain(self, name: str) -> None:
        """Delete a domain with its counts and ledger (the server may require an admin key)."""
        await self._send(delete_domain_call(name))


def ensure_domain(
    client: Domains,
    name: str,
    actions: Iterable[str],
    *,
    pseudocount: float | Sequence[float] | None = None,
    description: str = "",
    encoder: str | None = None,
    pseudocount_total: float | None = None,
    half_life: float | None = None,
    features: FeatureLayout | None = None,
) -> Domain:
    """`client.ensure_domain` as a function, the form the lifelong loop and experiments call."""
    return client.ensure_domain(
        name,
        list(actions),
        pseudocount=pseudocount,
        description=description,
        encoder=encoder,
        pseudocount_total=pseudocount_total,
        half_life=half_life,
        features=features,
    )
