from .templates import AggregateTemplate, load_or_make_template, make_template, template_from_pebbles  # noqa: F401
