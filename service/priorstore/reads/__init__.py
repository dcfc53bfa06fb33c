"""Reads: priors and snapshots of the counts, the ledger's history and its filters, and the
lanes and caches reads run through."""
