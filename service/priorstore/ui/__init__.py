"""The read-only dashboard's core: cached counts tables, their summaries, charts and worlds.

It reads through the same functions as the API (domains, ledger, history, priors) and never
writes; `api.ui_routes` serves its pages at /ui.
"""
