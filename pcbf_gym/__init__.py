"""pcbf_gym: point-cloud control barrier functions and preview planning for navigation."""
