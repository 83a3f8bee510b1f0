"""Before/after pictures for the batch (``--plots``): placeholder replaced by the overlay drawing."""
