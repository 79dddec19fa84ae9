"""Range images for ``lmnet`` and ``semantic-movable`` alike: projection, residual images, SalsaNext and
the small RangeNet, RangeNet++'s kNN, training caches and the release folders' YAML files."""
