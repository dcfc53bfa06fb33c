"""The engine and transactions, the schema, and one module per table that is its only writer."""
