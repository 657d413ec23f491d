"""The durable event log: records, schema, writer, reader, report."""
