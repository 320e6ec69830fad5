"""Recipes and incremental builds (issue 7).

- `recipe`: the TOML schema and its validation.
- `graph`: the product graph planned from a recipe and the requested targets.
- `hashing`, `cache`: product keys and the content-addressed cache of built products.
- `kinds`: what each product kind does (one `mrtool.tasks` call each).
- `executor`: where jobs run (in-process, a process pool; a cluster later).
- `engine`: deciding, explaining, running, recording; `progress`, `depfile`: what the user sees.

Nothing heavy is imported here: a no-op rebuild never imports numpy.
"""
