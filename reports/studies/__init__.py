"""mirror_neurons.reports.studies"""
