"""What a run's traces say: metrics, figures, the printed summary, CSV and MDF4 export."""
