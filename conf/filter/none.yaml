# No temporal filter: the filtered columns of predictions.csv repeat the raw values.
# Parameters: strasnet.inference.filters.make_filter; docs/predict.md, "Temporal filters".
name: none
