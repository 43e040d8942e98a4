"""AI2-THOR in and out: scraping offline navigation data from a live controller (``kgtool scenes scrape``)."""
