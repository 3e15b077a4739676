"""Pictures (matplotlib, Agg backend): drawn at the edge, from data the libraries computed."""
