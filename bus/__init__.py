"""The wire contract: packet schema, trajectory codecs, key expressions, Zenoh sessions."""
