"""Private implementation of wrapjax (see the package docstring for the layout)."""
