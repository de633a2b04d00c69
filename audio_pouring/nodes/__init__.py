"""One module per node, one Node subclass each, and a main()."""
