"""alignpref: active preference-based reward learning that targets the alignment you care about."""
